"""What the launch files under launch/ share: a graph written as data, and its launch description.

Every launch file declares ``ARGUMENTS`` ({name: (default, description)}) and ``NODES`` (a list
of node specs) at module level, without importing ``launch``, so a test can check them on a
machine without ROS 2's launch packages (test/graph/test_launch_files.py); its
``generate_launch_description()`` hands both to :func:`describe`, which imports ``launch`` and
``launch_ros`` only then. A node spec is a dict:

``executable``
    the push_planner executable (setup.py's console scripts).
``name``
    the node name, if not the one the node gives itself (:data:`NODE_NAMES`).
``parameters``
    {parameter: value}; a string ``"$arg"`` is the value of launch argument ``arg``, a string
    with ``$arg`` inside is that text with the argument's value put in.
``params_file``
    a parameter file: ``"config/<name>.yaml"`` with ``$arg`` allowed in ``<name>``; resolved in
    the package's share folder (on a ROS install) or the source tree (the scripts' route).
``condition``
    ``"$arg"``: the node starts only when that argument is true.
``ends_launch``
    whatever its exit status, the node's exit ends the launch (collect.launch.py's collector).

Any node that exits with a non-zero status ends the launch too, with the node's own reason in
its output: a bad argument (a negative push count, a missing model file) stops everything the
launch file started, at once.
"""
from __future__ import annotations

import re
from pathlib import Path

PACKAGE = "push_planner"
#: Nodes that ended a launch with a non-zero status (this process's launches; main's exit code).
FAILED: list = []
#: Node names that differ from their executable's name (the others are the executable's).
NODE_NAMES = {"collector_node": "collector", "recorder_node": "recorder"}
_ARG = re.compile(r"\$([a-z_][a-z0-9_]*)")


def node_name(spec: dict) -> str:
    """The name the node of ``spec`` runs under (its parameter file section)."""
    return spec.get("name") or NODE_NAMES.get(spec["executable"], spec["executable"])


def referenced_arguments(value) -> list[str]:
    """Names of the launch arguments that ``value`` (a spec's string) refers to."""
    return _ARG.findall(value) if isinstance(value, str) else []


def resolve(value, args: dict):
    """``value`` with the arguments' values put in (as a launch run would, for the test)."""
    if not isinstance(value, str):
        return value
    whole = _ARG.fullmatch(value)
    if whole:
        return args[whole.group(1)]
    return _ARG.sub(lambda m: str(args[m.group(1)]), value)


def share_dir() -> Path:
    """The package's share folder on a ROS install, else the source tree (scripts' route)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(PACKAGE))
        if (share / "config").is_dir():
            return share
    except Exception:  # noqa: BLE001 - not installed through ament: use the source tree
        pass
    return Path(__file__).resolve().parents[2]


def _substitution(value):
    """A launch substitution (or a plain value) for a spec's value."""
    from launch.substitutions import LaunchConfiguration
    if not isinstance(value, str) or not referenced_arguments(value):
        return value
    parts, pos = [], 0
    for m in _ARG.finditer(value):
        if m.start() > pos:
            parts.append(value[pos:m.start()])
        parts.append(LaunchConfiguration(m.group(1)))
        pos = m.end()
    if pos < len(value):
        parts.append(value[pos:])
    return parts[0] if len(parts) == 1 else parts


def describe(arguments: dict, nodes: list):
    """The LaunchDescription of ``arguments`` and ``nodes`` (module docstring)."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, RegisterEventHandler
    from launch.conditions import IfCondition
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node
    from launch_ros.parameter_descriptions import ParameterValue

    share = share_dir()
    actions = [DeclareLaunchArgument(name, default_value=str(default), description=text)
               for name, (default, text) in arguments.items()]
    for spec in nodes:
        parameters = []
        if "params_file" in spec:
            parameters.append(_substitution(str(share) + "/" + spec["params_file"]))
        values = {k: ParameterValue(_substitution(v)) if referenced_arguments(v) else v
                  for k, v in spec.get("parameters", {}).items()}
        if values:
            parameters.append(values)
        condition = (IfCondition(LaunchConfiguration(referenced_arguments(spec["condition"])[0]))
                     if "condition" in spec else None)
        node = Node(package=PACKAGE, executable=spec["executable"], name=spec.get("name"),
                    parameters=parameters, output="screen", emulate_tty=True,
                    condition=condition)
        actions.append(node)
        ends = bool(spec.get("ends_launch"))

        def on_exit(event, _context, ends=ends, exe=spec["executable"]):
            code = event.returncode
            if code == 0 and not ends:
                return None
            why = (f"{exe} finished" if code == 0 else
                   f"{exe} exited with status {code} (its reason is in its output above)")
            if code != 0:
                FAILED.append(why)
            return [LogInfo(msg=f"push_planner: {why}; stopping the launch"),
                    EmitEvent(event=Shutdown(reason=why))]

        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=on_exit)))
    return LaunchDescription(actions)


def main(argv=None) -> int:
    """``python -m push_planner.runs.launch_support FILE.launch.py [name:=value]...``: what
    ``ros2 launch`` does with one file, where launch and launch_ros import but ros2cli is not
    installed. Ctrl-C stops the launch; the exit status is the launch service's."""
    import argparse
    import sys
    p = argparse.ArgumentParser(description=main.__doc__.split("\n")[0])
    p.add_argument("file", type=Path, help="a launch file, e.g. launch/sim.launch.py")
    p.add_argument("arguments", nargs="*", help="launch arguments as name:=value")
    args = p.parse_args(argv)
    pairs = []
    for a in args.arguments:
        name, sep, value = a.partition(":=")
        if not sep or not name:
            p.error(f"'{a}' is not name:=value")
        pairs.append((name, value))
    if not args.file.exists():
        p.error(f"no launch file {args.file}")
    try:
        from launch import LaunchDescription, LaunchService
        from launch.actions import IncludeLaunchDescription
        from launch.launch_description_sources import PythonLaunchDescriptionSource
    except ImportError as exc:
        print(f"launch_support: launch is not importable ({exc}); on a ROS install use "
              f"'ros2 launch {PACKAGE} {args.file.name}', else the scripts under scripts/",
              file=sys.stderr)
        return 2
    import signal
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # started in the background by a shell
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # Without a terminal, no Ctrl-C reaches the nodes' process group: launch must pass SIGINT on
    # (what `ros2 launch -n` does).
    service = LaunchService(argv=[f"{n}:={v}" for n, v in pairs],
                            noninteractive=not sys.stdin.isatty())
    service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(args.file.resolve())), launch_arguments=pairs)]))
    rc = service.run()
    # The launch files import this module by its name; run as __main__ it is a second copy.
    from push_planner.runs import launch_support
    if rc == 0 and launch_support.FAILED:
        print(f"launch_support: {launch_support.FAILED[0]}", file=sys.stderr)
        return 1
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
