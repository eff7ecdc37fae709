# ROS 2 parameter file of the live twin (twin.sh passes it to every node).
# Model parameters are the simulator's model.<symbol> parameters (the paper's symbols, SI
# units); unset ones come from vibsep_core's shipped defaults or from params_file.
/**/simulator:
  ros__parameters:
    variant: exact            # exact | paper (needs a restart)
    physics_dt: 0.001         # s (needs a restart)
    real_time_factor: 1.0     # 0 = as fast as possible
    state_rate: 200.0         # Hz of simulated time: pose, twist, joint states, points, /clock
    marker_rate: 10.0         # Hz of simulated time: RViz markers
    trail_duration: 0.5       # s of simulated time shown as marker trails
    max_catch_up_steps: 1000  # physics steps (1 s) one late tick may catch up
    # model.drive: self_synchronised  # geared (default) | self_synchronised: a motor per shaft,
                                      # no gear (a change at run time goes on from rest)
/**/motor:
  ros__parameters:
    max_speed: 160.0          # rad/s, largest accepted speed command
    acceleration: 50.0        # rad/s^2 ramp limit
    pi_enabled: false         # PI speed loop on the measured shaft speed
    kp: 0.5
    ki: 5.0
# Read by twin.sh itself (not a node): restart nodes that die (like --respawn), with backoff.
/**/supervisor:
  ros__parameters:
    respawn: false              # true: restart a dead node instead of stopping the twin
    respawn_initial_delay: 0.2  # s before the first restart
    respawn_max_delay: 30.0     # s; the delay doubles per death within the stable period
    respawn_stable_period: 60.0 # s a node must run for its next death to count as a first
/**/logger:
  ros__parameters:
    max_bagfile_duration: 600.0 # s per .mcap split file (0: one file)
    # The bag grows about 1.2 GB an hour: a twin left running would fill the disk in days.
    # 10 GB keep the last 8 h or so (whole split files deleted, oldest first).
    retain_bytes: 10000000000   # bytes the bag may hold, oldest split files deleted (0: all kept)
    retain_duration: 0.0        # s of receive time kept (0: all kept)
# rerun-sdk 0.41's file sink keeps an index entry of every chunk in memory until the file is
# closed (the footer `rerun rrd verify` needs; ~0.9 kB of RSS a chunk, one chunk per entity and
# batch): one file grows the visualizer without bound (+14.6 % in a 10 min soak). Segments drop
# the index every segment_duration; retain_bytes bounds the disk; larger batches send fewer
# chunks. One file: segment_duration and retain_* 0.
/**/visualizer:
  ros__parameters:
    batch_period: 2.0           # s of sim time per batch (node default 0.25 s, for a live
                                # viewer: sink spawn, connect, serve); a quarter of the chunks
    segment_duration: 60.0      # s per .rrd segment twin_0000.rrd ... (0: one twin.rrd)
    retain_bytes: 1000000000    # bytes the segments may hold, oldest deleted (0: all kept)
    retain_duration: 0.0        # s a closed segment is kept (0: all kept)
