"""Test configuration: every test session gets its own ROS_DOMAIN_ID and keeps DDS on loopback;
every process a test starts is ended by process group at teardown, also when the test fails."""
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # test/ros_helpers.py

# Set before rclpy is imported anywhere in this process, and inherited by every child process.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _test_domain() -> int:
    """This process's ROS domain: PUSH_TEST_DOMAIN_ID if set, else one drawn from the pid.
    Under ``pytest -n K`` (pytest-xdist) the controller draws an odd base before its workers
    start and passes it on (PUSH_TEST_DOMAIN_BASE); worker gwI uses base + I, so two workers
    never share a domain. Ids 1..101 are unused by the project's scripts (42, scripts/env.sh's
    default, is replaced by 101)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    if "PUSH_TEST_DOMAIN_ID" in os.environ:
        return int(os.environ["PUSH_TEST_DOMAIN_ID"]) + index
    base = int(os.environ.setdefault("PUSH_TEST_DOMAIN_BASE", str(1 + 2 * (os.getpid() % 50))))
    domain = base + index
    return domain if domain != 42 else 101


os.environ["ROS_DOMAIN_ID"] = str(_test_domain())
os.environ.setdefault("PYTHONUNBUFFERED", "1")
# The project's Fast DDS profile (as scripts/env.sh sets it): services wait for a new client's
# response reader instead of dropping the answer.
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE",
                      str(ROOT / "config" / "dds" / "fastdds_profiles.xml"))


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=os.environ.get("PUSH_TEST_SLOW") == "1",
                     help="also run the tests marked slow (long load and soak runs); "
                          "PUSH_TEST_SLOW=1 does the same")


#: The graph tests that start the most processes or train models (about 680 s of the suite's
#: 1070 s of graph tests at 206e190, `--durations=0`): one xdist worker runs them one after the
#: other (xdist group "graph"); the lighter rest (about 400 s, mostly waiting on nodes that
#: start, fail or answer) run one after the other on the other worker (group "graph_light"),
#: before its unit tests. So at most two graphs run at once, one of them light.
HEAVY_GRAPH_FILES = frozenset({
    "test_integration_demo.py", "test_faults.py", "test_model_tools.py", "test_sim_runs.py",
    "test_mppi_node.py", "test_parallel_episodes.py", "test_data_collect_sim.py",
    "test_mit_tools.py"})


def pytest_collection_modifyitems(config, items):
    """test/unit/ items get the marker ``unit``, test/graph/ items ``graph`` (``-m unit`` runs
    the fast in-process tests alone) and an xdist group (HEAVY_GRAPH_FILES: ``graph``, the
    rest ``graph_light``); ``slow`` items are skipped unless --slow is given."""
    skip_slow = pytest.mark.skip(reason="slow: run with --slow or PUSH_TEST_SLOW=1")
    for item in items:
        layer = Path(str(item.fspath)).parent.name
        if layer in ("unit", "graph"):
            item.add_marker(getattr(pytest.mark, layer))
        if layer == "graph":
            # `pytest -n 2 --dist loadgroup` (scripts/test.sh): each group runs on one worker,
            # its tests one after the other (the largest group is handed out first, so the two
            # groups start on different workers); the unit tests fill the rest.
            heavy = Path(str(item.fspath)).name in HEAVY_GRAPH_FILES
            item.add_marker(pytest.mark.xdist_group("graph" if heavy else "graph_light"))
        if "slow" in item.keywords and not config.getoption("--slow"):
            item.add_marker(skip_slow)


def pytest_configure(config):
    # A suite started in the background (CI) begins with SIGINT ignored, and every process a
    # test starts would inherit that: scripts could not be stopped with SIGINT.
    from push_planner.runs.launching import restore_sigint
    restore_sigint()


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}")


@pytest.fixture
def launch(tmp_path, request):
    """A :class:`ros_helpers.Launcher`; every process it started is stopped at teardown.

    When the test failed, the tail of each process's log is printed to help diagnosis.
    """
    from ros_helpers import Launcher

    launcher = Launcher(tmp_path / "logs")
    yield launcher
    launcher.stop_all()
    failed = getattr(request.node, "rep_call", None)
    if failed is not None and failed.failed:
        for proc in launcher.processes:
            print(f"\n----- log of {proc.name} (pid {proc.pid}) -----\n{proc.log()[-4000:]}")


@pytest.fixture
def graph():
    """A :class:`ros_helpers.GraphClient` for the test's own publishers, subscribers, clients."""
    from ros_helpers import GraphClient

    client = GraphClient("test_client")
    yield client
    client.close()


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)
