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


def pytest_collection_modifyitems(config, items):
    """test/unit/ items get the marker ``unit``, test/graph/ items ``graph`` (``-m unit`` runs
    the fast in-process tests alone) and the xdist group ``graph``; ``slow`` items are
    skipped unless --slow is given."""
    skip_slow = pytest.mark.skip(reason="slow: run with --slow or PUSH_TEST_SLOW=1")
    for item in items:
        layer = Path(str(item.fspath)).parent.name
        if layer in ("unit", "graph"):
            item.add_marker(getattr(pytest.mark, layer))
        if layer == "graph":
            # `pytest -n 2 --dist loadgroup` (scripts/test.sh): the graph tests run one after
            # the other on one worker (each starts several nodes; two graphs at once on two
            # cores would starve each other), the unit tests beside them on the other.
            item.add_marker(pytest.mark.xdist_group("graph"))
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
