"""What every vibsep node shares: parameter descriptors and the jazzy-demo main loop."""

import dataclasses
import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Collection, Sequence
from typing import Any

import rclpy
import rclpy.logging
from rcl_interfaces.msg import (  # type: ignore[import-untyped]  # rosidl-generated: no py.typed
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from vibsep_core.exit_codes import EXIT_USAGE

#: A node's bad configuration ends its process with the usage status: a restart cannot fix it.
#: (The supervisor's name for :data:`vibsep_core.exit_codes.EXIT_USAGE`.)
EXIT_BAD_CONFIGURATION = EXIT_USAGE
STOP_POLL_S = 0.1  # s; longest a stop signal waits for the spin loop to see it
#: s the main thread's nodes spin on at a stop once the own thread's have stopped (run_nodes):
#: several of the logger's 50 ms drains.
DRAIN_S = 0.3

# The placeholder node of a participant started before its node was known (:func:`prepare`).
_prepared: Node | None = None


def prepare(name: str) -> None:
    """Start this process's DDS participant now, for a node whose command line comes later.

    A new participant's endpoints are often found late by the others: on this project's 2-core
    machine a running subscriber received a new process's first message a median 0.75 s and up
    to 4.8 s after its publisher was created (over 1 s in 5 of 12 trials), against 0.06 s at
    most for a new publisher of a participant already discovered
    (``launch_scripts/bench_discovery.py``). Most delays fall just under Fast DDS's 3 s
    announcement period, as if a first exchange were lost and repeated a period later. A
    standby (:mod:`vibsep_ros.supervisor.standby`) calls this while it waits: its participant, held by a
    hidden placeholder node ``_standby_<name>_<pid>``, is known to every other one by the time
    it takes over, and the next :func:`run_nodes` creates its nodes in it.
    """
    global _prepared
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    # Hidden (leading underscore) and unique: a fleet has one standby per twin.
    _prepared = Node(f'_standby_{name}_{os.getpid()}', start_parameter_services=False,
                     enable_rosout=False)


def release_prepared() -> None:
    """Shut down the participant of :func:`prepare` if no node took it (a standby not needed)."""
    global _prepared
    if _prepared is not None:
        _prepared.destroy_node()
        _prepared = None
        rclpy.try_shutdown()


def _spin_until_stopped(executor: Executor, stop: threading.Event,
                        failed: list[BaseException]) -> None:
    """Spin ``executor`` until ``stop`` or shutdown; a callback's exception goes to ``failed``
    and sets ``stop``."""
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        stop.set()
    except BaseException as error:  # handed to the main thread, raised there
        failed.append(error)
        stop.set()


def _spin_for(executor: Executor, seconds: float, failed: list[BaseException]) -> None:
    """Spin ``executor`` for ``seconds`` (while the context is valid); an exception goes to
    ``failed``."""
    deadline = time.monotonic() + seconds
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=min(STOP_POLL_S, max(0.0, deadline - time.monotonic())))
    except (KeyboardInterrupt, ExternalShutdownException):
        return  # a second stop ends the drain: the nodes are destroyed with what they took
    except BaseException as error:  # handed to the caller, raised there
        failed.append(error)


def descriptor(description: str, type_: int, *, floating: tuple[float, float] | None = None,
               integer: tuple[int, int] | None = None, constraints: str = '',
               read_only: bool = False) -> ParameterDescriptor:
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
    read_only : bool
        Whether the value is fixed once the node has started (set it on the command line).
    """
    result = ParameterDescriptor(description=description, type=type_,
                                 additional_constraints=constraints, read_only=read_only)
    if floating is not None:
        result.floating_point_range = [
            FloatingPointRange(from_value=float(floating[0]), to_value=float(floating[1]), step=0.0)]
    if integer is not None:
        result.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1], step=1)]
    return result


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One row of a node's parameter table (:func:`declare_parameters`).

    Attributes
    ----------
    name : str
    default : bool, int, float, str or list
        The value when the configuration gives none; its Python type sets the parameter type
        unless ``type_`` does (an empty list needs it).
    description : str
        What the parameter means, with its unit.
    floating, integer : tuple of two numbers, optional
        Inclusive ``(low, high)`` range of a double or integer parameter.
    constraints : str
        Further rules in words.
    type_ : int, optional
        ``rcl_interfaces.msg.ParameterType`` constant.
    read_only : bool
        Fixed once the node has started.
    """

    name: str
    default: object
    description: str
    floating: tuple[float, float] | None = None
    integer: tuple[int, int] | None = None
    constraints: str = ''
    type_: int | None = None
    read_only: bool = False


_TYPES = ((bool, ParameterType.PARAMETER_BOOL), (int, ParameterType.PARAMETER_INTEGER),
          (float, ParameterType.PARAMETER_DOUBLE), (str, ParameterType.PARAMETER_STRING))
_ARRAY_TYPES = {ParameterType.PARAMETER_BOOL: ParameterType.PARAMETER_BOOL_ARRAY,
                ParameterType.PARAMETER_INTEGER: ParameterType.PARAMETER_INTEGER_ARRAY,
                ParameterType.PARAMETER_DOUBLE: ParameterType.PARAMETER_DOUBLE_ARRAY,
                ParameterType.PARAMETER_STRING: ParameterType.PARAMETER_STRING_ARRAY}


def _parameter_type(value: object) -> int:
    if isinstance(value, (list, tuple)):
        if not value:
            raise TypeError('default: an empty list needs type_ (its element type is unknown)')
        return _ARRAY_TYPES[_parameter_type(value[0])]
    for python_type, parameter_type in _TYPES:  # bool before int: a bool is an int
        if isinstance(value, python_type):
            return parameter_type
    raise TypeError(f'default: must be a bool, int, float, str or list of them (got {value!r})')


def default_value(table: Sequence[ParameterSpec], name: str) -> Any:
    """The default of parameter ``name`` in ``table`` (for what must follow it: benchmarks,
    tests)."""
    for spec in table:
        if spec.name == name:
            return spec.default
    raise KeyError(f'{name}: no such parameter in the table')


def declare_parameters(node: Node, table: Sequence[ParameterSpec]) -> None:
    """Declare every parameter of ``table`` on ``node``, typed and with its range."""
    for spec in table:
        type_ = spec.type_ if spec.type_ is not None else _parameter_type(spec.default)
        node.declare_parameter(spec.name, spec.default, descriptor(
            spec.description, type_, floating=spec.floating, integer=spec.integer,
            constraints=spec.constraints, read_only=spec.read_only))


#: A node to create: ``(node class, keyword arguments of its constructor, logger name)``.
NodeEntry = tuple[type[Node], dict[str, Any], str]


def run(node_class: type[Node], configuration_errors: tuple[type[Exception], ...],
        args: list[str] | None = None, *, logger_name: str | None = None,
        executor_class: Callable[[], Executor] = SingleThreadedExecutor) -> int:
    """Create ``node_class()`` and spin it until SIGINT, SIGTERM or shutdown.

    Parameters
    ----------
    node_class : type
        A ``rclpy.node.Node`` subclass taking no positional arguments.
    configuration_errors : tuple of exception types
        Raised by the constructor for a bad configuration: logged as one line, exit code
        :data:`EXIT_BAD_CONFIGURATION`.
    args : list of str, optional
        Command-line arguments for ``rclpy.init``.
    logger_name : str, optional
        Logger that reports a bad configuration (default: the class name); the node's name.
    executor_class : callable
        Makes the executor to spin in (an ``Executor`` class). ``rclpy.experimental.EventsExecutor`` dispatches ready
        timers and messages from a C++ event queue instead of rebuilding a wait set per
        wake-up: a third of the CPU for a node woken hundreds of times a second.

    Returns
    -------
    int
        Process exit code: 0 after a clean stop, :data:`EXIT_BAD_CONFIGURATION` for a bad
        configuration.

    Notes
    -----
    The stop signals only set a flag that the spin loop checks at least every
    :data:`STOP_POLL_S`. rclpy's own handlers would instead shut the context down and raise
    ``KeyboardInterrupt`` wherever the main thread happens to be — inside a callback, even
    inside a C call, where it surfaces as another exception — and the node's last log lines and
    file writes in ``destroy_node`` would then find the context gone. Here the node is
    destroyed while the context is still valid, then the context is shut down.
    """
    return run_nodes([(node_class, {}, logger_name or node_class.__name__)],
                     configuration_errors, args, executor_class=executor_class)


def run_nodes(nodes: Sequence[NodeEntry], configuration_errors: tuple[type[Exception], ...],
              args: list[str] | None = None, *,
              executor_class: Callable[[], Executor] = SingleThreadedExecutor,
              own_thread: Collection[str] = ()) -> int:
    """Create several nodes in this process and spin them in one executor (see :func:`run`).

    Parameters
    ----------
    nodes : list of (type, dict, str)
        ``(node class, keyword arguments of its constructor, logger name)`` in creation order;
        they are destroyed in the reverse order.
    configuration_errors, args, executor_class
        As for :func:`run`; a bad configuration of any node destroys those already created.
    own_thread : collection of str
        Logger names of nodes spun in a second executor of their own, in a thread of its own:
        their timers do not wait behind the others' callbacks (the GIL still passes between
        the two threads every few milliseconds at most). An exception in that thread's
        callbacks stops every node and is raised here, as one of the main thread's would be.
        At a stop that thread ends first, and the others spin on for :data:`DRAIN_S` to take
        what it last published (the simulator's last tick, for a logger in the main thread).

    Returns
    -------
    int
        Process exit code: 0 after a clean stop, :data:`EXIT_BAD_CONFIGURATION` for a bad
        configuration.
    """
    global _prepared
    placeholder, _prepared = _prepared, None
    if placeholder is None:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    else:
        # The context was made before the command line was known: the command line's ROS
        # arguments become each node's own, as a host gives them (vibsep_ros.supervisor.host).
        ros_arguments = list(sys.argv[1:] if args is None else args)
        nodes = [(node_class, {'cli_args': ros_arguments, 'use_global_arguments': False,
                               **kwargs}, logger_name)
                 for node_class, kwargs, logger_name in nodes]
    stop = threading.Event()
    previous = {number: signal.signal(number, lambda *_: stop.set())
                for number in (signal.SIGINT, signal.SIGTERM)}
    created: list[Node] = []
    names: list[str] = []
    refused: tuple[type[Exception], ...] = (ParameterException, *configuration_errors)
    try:
        try:
            for node_class, kwargs, logger_name in nodes:
                try:
                    created.append(node_class(**kwargs))
                    names.append(logger_name)
                except refused as error:
                    rclpy.logging.get_logger(logger_name).fatal(f'cannot start: {error}')
                    for node in reversed(created):
                        node.destroy_node()
                    return EXIT_BAD_CONFIGURATION
        finally:
            # Once the nodes hold the participant (or none will), the placeholder goes.
            if placeholder is not None:
                placeholder.destroy_node()
        executor = executor_class()
        side = executor_class() if own_thread else None
        spinning = {}
        for node, name in zip(created, names, strict=True):
            spinning[node] = side if side is not None and name in own_thread else executor
            spinning[node].add_node(node)
        # What exists now (modules, compiled kernels, the nodes: 180 000 objects in a one-process
        # twin) lives as long as the process. A full collection walks every object it tracks,
        # holding the GIL, and the physics thread waits: 190-205 ms in that twin, 2-32 ms with
        # them frozen out of the collector's sight (RESULTS.md, "Garbage collection").
        gc.collect()
        gc.freeze()
        failed: list[BaseException] = []
        thread = None
        if side is not None:
            thread = threading.Thread(target=_spin_until_stopped, args=(side, stop, failed),
                                      name='own_thread_nodes', daemon=True)
            thread.start()
        try:
            _spin_until_stopped(executor, stop, failed)
        finally:
            stop.set()
            if thread is not None:
                thread.join()
                if not failed:
                    # The own thread's nodes publish no more: the others take what they sent.
                    _spin_for(executor, DRAIN_S, failed)
            for node in reversed(created):
                spinning[node].remove_node(node)
                node.destroy_node()
            executor.shutdown()
            if side is not None:
                side.shutdown()
        if failed:
            raise failed[0]
        return 0
    finally:
        rclpy.try_shutdown()
        for number, handler in previous.items():
            signal.signal(number, handler)
