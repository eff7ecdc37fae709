# Vibrating separator of Stoyanov et al. (seed paper), section 5 table and section 6 case, SI units.
# Angles in rad, lengths in m. Paper frame: +x points down (gravity), z along the shaft axes.
M: 52.37          # kg, vibrating frame
M_d: 7.37         # kg, each unbalanced shaft
J_x1: 2.88        # kg m^2, frame principal moments of inertia
J_y1: 1.63
J_z1: 2.81
J_xd: 0.07        # kg m^2, each unbalanced shaft about its centre of mass
J_yd: 0.07
J_zd: 0.015
y_d: 0.0057       # m, eccentricity (paper range 0 .. 0.019), section 6 case
x_1: 0.0          # m, leaf-spring attachment points (x_1, +-y_1, +-z_1) in the frame
y_1: 0.235
z_1: 0.290
b_x: 273.5        # N s/m, each leaf spring, in the spring frame rotated by beta about z
b_y: 26.5
b_z: 77.0
b_x5: 126.4       # N s/m, flexible coupling, fixed frame
b_y5: 126.4
b_z5: 87.4
k_x: 882143.2     # N/m, each leaf spring
k_y: 4801.0
k_z: 18946.3
k_x5: 9996.7      # N/m, flexible coupling
k_y5: 9996.7
k_z5: 54699.9
r_c: 0.050        # m, coupling point (x_5, y_5) = (-r_c cos beta, r_c sin beta)
z_5: -0.320       # m
beta: 0.0         # rad, inclination of the excitation force (paper range 0 .. pi/2)
r_O21: [-0.050, 0.0, 0.0]   # m, axis of shaft 1 in the frame
r_O22: [0.050, 0.0, 0.0]    # m, axis of shaft 2 in the frame
g: 9.81           # m/s^2
omega: 104.72     # rad/s, no-load speed of the motor (1000 rpm)
# N m, stall torque. Not given in the paper. 10 N m is the stall torque of a small
# (about 0.25 kW, 1000 rpm) DC motor, roughly four times its 2.4 N m rated torque. It runs the
# machine up through the frame resonances in under 2 s; steady running needs only about
# 0.02 N m for the frame's damping and 0.045 N m for the bearings, so the steady slip is about
# 0.7 % of omega. A
# 0.15 N m motor on frictionless bearings is held at the first resonance, 19.7 rad/s (Sommerfeld
# effect).
T_s: 10.0
# Faults of a real machine; these defaults are the paper's healthy machine. Leaf springs by
# corner: 1 = (x_1, +y_1, +z_1), 2 = (x_1, +y_1, -z_1), 3 = (x_1, -y_1, +z_1), 4 = (x_1, -y_1, -z_1).
spring_stiffness_factors: [1.0, 1.0, 1.0, 1.0]  # multiply (k_x, k_y, k_z) of spring i; 0 = broken
spring_damping_factors: [1.0, 1.0, 1.0, 1.0]    # multiply (b_x, b_y, b_z) of spring i
unbalance_factors: [1.0, 1.0]    # multiply the eccentricity y_d of shaft 1 / shaft 2 (masses unchanged)
gear_phase_error: 0.0            # rad, shaft 2 turns at -phi_d + gear_phase_error
# The drive. drive: geared (the paper's, the default when not given) or self_synchronised (no
# gear: each shaft its own motor, 8 degrees of freedom); motor_model: linear (Eq. 23, the
# default) or induction (Kloss curve). Both are names, not numbers: give them here or with
# --set drive=self_synchronised.
# Motor 2 of the self_synchronised drive (shaft 2), the same straight line as motor 1.
T_s_2: 10.0       # N m, stall torque
omega_2: 104.72   # rad/s, no-load speed
initial_phase_difference: 0.0   # rad, delta = phi_1 - phi_2 at the start (shaft 2 at -delta)
# motor_model induction: Kloss curve T = 2 T_k / (s / s_k + s_k / s), s = 1 - speed / omega
# (omega, omega_2 are then the synchronous speeds). 6 N m and 0.3 are a 0.25 kW, 1000 rpm
# vibrator motor's: 2.5 times its 2.4 N m rated torque, rated slip 7 %.
T_k: 6.0          # N m, breakdown torque of motor 1
s_k: 0.3          # breakdown slip of motor 1
T_k_2: 6.0        # N m, motor 2
s_k_2: 0.3
# N m/rad, torsional spring k_t (phi_1 - phi_2 - gear_phase_error) between the two shafts of
# the self_synchronised drive; 0: none (the frame alone couples them). A stiff one stands in
# for the gear.
k_t: 0.0
# Bearing friction of each shaft against the frame (geared: both shafts' act on phi_d), a
# Coulomb torque smoothed over 0.1 rad/s (T_c tanh(speed / 0.1 rad/s)) and a viscous one.
# Not given in the paper. With these a machine whose motor is switched off coasts down from
# 1000 rpm through its resonances to 7 rad/s in about 50 s (67 s without the gear); running,
# they take 0.045 N m of the motor and lower the steady speed by 0.44 % (the steady amplitudes
# move by under 1 %). A file without them has no friction.
bearing_friction_torque: 0.02     # N m, each shaft
bearing_viscous_friction: 2.0e-5  # N m s, each shaft
# Material on the deck: a point mass moving with the frame at material_position (frame
# coordinates, m, from the empty frame's centre of mass, like the springs' points), its weight
# sagging the springs, and the bed's dissipation, an isotropic dashpot at that point against
# its absolute velocity. A file without them carries no material.
material_mass: 0.0                      # kg
material_position: [0.0, 0.0, 0.0]      # m
material_damping: 0.0                   # N s/m
# Random impacts of the material: a Poisson rate, each an impulse normal to the deck at
# material_position drawn from a Pareto law (P(J > j) = (J_m / j)^a, shape a, smallest impulse
# J_m), reproducible from the seed. Rate or scale 0: none.
material_impact_rate: 0.0     # 1/s
material_impact_shape: 2.5    # a, in [1.01, 20]
material_impact_scale: 0.0    # N s, J_m
material_impact_seed: 0       # integer in [0, 2^32 - 1]
