"""Every user-facing script answers --help with its usage, the options it accepts and an
example, exits 0; an unknown option exits 2 with the reason, and starts nothing."""
import os
import re
import socket
import subprocess
import time

import pytest

from ros_helpers import ROOT

SCRIPTS = ["scripts/demo.sh", "scripts/experiments.sh", "scripts/collect.sh", "scripts/train.sh",
           "scripts/plan.sh", "scripts/serve_model.sh", "scripts/launch_sim.sh",
           "bench/run_all.sh"]


def case_options(path) -> set:
    """The long options a script's own ``case`` statements accept (``--name)`` patterns)."""
    options = set()
    for line in (ROOT / path).read_text().splitlines():
        m = re.match(r"\s*([-a-z0-9|]+)\)", line)  # a case pattern: "  --out|-o)"
        if m:
            options |= {o for o in m.group(1).split("|") if o.startswith("--")}
    return options - {"--help"}


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_names_the_options_and_an_example(script):
    r = subprocess.run(["bash", str(ROOT / script), "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert re.search(r"usage", text, re.I), text
    assert re.search(r"e\.g\.|example", text, re.I), f"{script} --help shows no example"
    missing = [o for o in case_options(script) if o not in text]
    assert not missing, f"{script} --help does not name {missing}"
    assert "#" not in text.splitlines()[0], text.splitlines()[0]


# What a script needs before an option is looked at (train.sh: push_train's required ones).
VALID_START = {"scripts/train.sh": ["--bags", "b", "--model", "emdn", "--out", "o.pt"],
               "scripts/experiments.sh": ["exp1"]}


@pytest.mark.parametrize("script", SCRIPTS)
def test_an_unknown_option_exits_2_with_the_reason(script):
    r = subprocess.run(["bash", str(ROOT / script), *VALID_START.get(script, []),
                        "--no-such-option"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stdout[-500:], r.stderr[-500:])
    assert "no-such-option" in r.stderr or "unrecognized" in r.stderr, r.stderr


def _free_port() -> int:
    with socket.socket() as s:       # a port nobody listens on once closed
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, words", [
    (["--workers", "0"], "--workers must be a whole number from 1 to 16, got 0"),
    (["--workers", "17"], "--workers must be a whole number from 1 to 16, got 17"),
    (["--ray", "127.0.0.1:{port}"], "cannot reach a Ray cluster at '127.0.0.1:"),
])
def test_the_study_refuses_bad_parallel_options_at_start_up(tmp_path, args, words):
    """`scripts/experiments.sh study` with --workers 0 or an unreachable Ray address: exit 2
    with the reason, before anything is started (no output folder, no graph)."""
    out = tmp_path / "never"
    argv = [a.format(port=_free_port()) for a in args]
    env = dict(os.environ, PUSH_DEMO_DOMAIN_ID=os.environ["ROS_DOMAIN_ID"])
    t0 = time.monotonic()
    r = subprocess.run(["bash", str(ROOT / "scripts/experiments.sh"), "study", "--out",
                        str(out), *argv], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 2, r.stdout + r.stderr
    assert words in r.stderr, r.stderr
    assert not out.exists() and "study:" not in r.stdout, r.stdout
    assert time.monotonic() - t0 < 60.0
