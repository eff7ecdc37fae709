"""What every vibsep node shares: parameter descriptors and the jazzy-demo main loop."""

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

EXIT_BAD_CONFIGURATION = 2


def descriptor(description, type_, *, floating=None, integer=None, constraints=''):
    """A ``ParameterDescriptor`` with an optional closed range.

    Parameters
    ----------
    description : str
        What the parameter means, with its unit.
    type_ : int
        ``rcl_interfaces.msg.ParameterType`` constant.
    floating, integer : tuple of two numbers, optional
        Inclusive ``(low, high)`` range for a double or integer parameter.
    constraints : str
        Further rules in words (``additional_constraints``).
    """
    result = ParameterDescriptor(description=description, type=type_,
                                 additional_constraints=constraints)
    if floating is not None:
        result.floating_point_range = [
            FloatingPointRange(from_value=float(floating[0]), to_value=float(floating[1]), step=0.0)]
    if integer is not None:
        result.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1], step=1)]
    return result


def run(node_class, configuration_errors, args=None, *, logger_name=None):
    """Create ``node_class()`` and spin it until Ctrl-C or shutdown.

    Parameters
    ----------
    node_class : type
        A ``rclpy.node.Node`` subclass taking no positional arguments.
    configuration_errors : tuple of exception types
        Raised by the constructor for a bad configuration: logged as one line, exit code 2.
    args : list of str, optional
        Command-line arguments for ``rclpy.init``.
    logger_name : str, optional
        Logger that reports a bad configuration (default: the class name); the node's name.

    Returns
    -------
    int
        Process exit code: 0 after a clean stop, 2 for a bad configuration.

    Notes
    -----
    A stop signal can shut the context down while the executor builds its wait set; rclpy
    then raises ``RCLError``. The node is destroyed (files finished) on the way out, so that is
    a clean stop too.
    """
    rclpy.init(args=args)
    try:
        node = node_class()
    except (ParameterException, *configuration_errors) as error:
        rclpy.logging.get_logger(logger_name or node_class.__name__).fatal(f'cannot start: {error}')
        rclpy.try_shutdown()
        return EXIT_BAD_CONFIGURATION
    except KeyboardInterrupt:
        rclpy.try_shutdown()
        return 0
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
