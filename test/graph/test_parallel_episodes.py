"""The study's parallel episodes (push_planner.runs.parallel): the same episodes give the same
records on one graph in turn, on two graphs at once (each in its own ROS domain) and as tasks of
a local Ray cluster; bad worker counts and an unreachable Ray address are refused at once."""
import os
import socket
import time
from dataclasses import replace

import numpy as np
import pytest

from push_models.io import save_model
from push_models.quasistatic import QuasiStaticPushModel
from push_planner.runs import aversion, parallel

# Worker domains (base .. base + 15) clear of this session's own (test/conftest.py: 1-100).
_SESSION = int(os.environ["ROS_DOMAIN_ID"])
os.environ.setdefault("PUSH_WORKER_DOMAIN_BASE", str(_SESSION % 80 + 3))
FAST = {"push_budget": 2, "num_samples": 32, "decay_steps": 3, "seed": 5,
        "position_tolerance": aversion.POSITION_TOLERANCE,
        "angle_tolerance": aversion.ANGLE_TOLERANCE}
# Only the records' path measures read the heat map: a flat one will do.
HEAT = (np.zeros((2, 2)), np.array([-0.45, 0.45]), np.array([-0.35, 0.35]))


def _what_counts(records):
    """What must agree between runs: every pose and every push's command, status and
    prediction."""
    return [(r["key"], r["poses"], [(p["status"], p["action"], p.get("predicted_pose"))
                                    for p in r["push_records"]]) for r in records]


def test_two_episodes_give_the_same_records_alone_on_two_workers_and_through_ray(tmp_path):
    model = save_model(QuasiStaticPushModel(), tmp_path / "analytic.pt")
    episodes = tuple(parallel.Episode(f"gamma0/seed5/pair{i}", tuple(s), tuple(g), 5000 + i,
                                      i, 5)
                     for i, (s, g) in enumerate(aversion.crossing_pairs(2, seed=5)))
    whole = parallel.Chunk("gamma0", "planar_gamma0.yaml", False, FAST, {},
                           str(tmp_path / "one"), str(model), HEAT, episodes)
    lines = []
    t0 = time.monotonic()
    alone = [r for recs in parallel.run_chunks([whole], 1, progress=lambda *a: lines.append(a))
             for r in recs]
    t_alone = time.monotonic() - t0
    assert [a[:2] for a in lines] == [(1, 2), (2, 2)] and "ETA" in lines[-1][2]
    halves = [replace(whole, log_dir=str(tmp_path / f"two{k}"), episodes=(e,))
              for k, e in enumerate(episodes)]
    two = [r for recs in parallel.run_chunks(halves, 2) for r in recs]
    ray = pytest.importorskip("ray")
    try:   # one task with both episodes, as a chunk of the study goes to one Ray task
        through_ray = [r for recs in parallel.run_chunks(
            [replace(whole, log_dir=str(tmp_path / "ray"))], ray_address="local")
            for r in recs]
    finally:
        ray.shutdown()
    assert all(r["pushes"] >= 1 for r in alone), alone
    # each push's record holds the planner's prediction of it: the model's mean from the pose
    # before under the command sent
    analytic = QuasiStaticPushModel()
    for rec in (p for r in alone for p in r["push_records"] if p["executed"]):
        expect = analytic.predict_numpy(np.array([rec["pose_before"]]),
                                        np.array([rec["action"]])).mean[0]
        np.testing.assert_allclose(rec["predicted_pose"], expect, atol=2e-5)
        assert rec["predicted_uncertainty"] > 0
    assert _what_counts(two) == _what_counts(alone)
    assert _what_counts(through_ray) == _what_counts(alone)
    print(f"one graph in turn {t_alone:.1f} s")


@pytest.mark.parametrize("workers", [0, -1, 17, 1.5])
def test_bad_worker_counts_are_refused(workers):
    with pytest.raises(ValueError, match="--workers must be a whole number from 1 to 16"):
        parallel.run_chunks([], workers)


def test_an_unreachable_ray_address_is_refused_at_once():
    with socket.socket() as s:       # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="cannot reach a Ray cluster at '127.0.0.1:"):
        parallel.connect_ray(f"127.0.0.1:{port}")
    assert time.monotonic() - t0 < 10.0


def test_split_and_eta():
    eps = list(range(7))
    assert [len(p) for p in parallel.split(eps, 3)] == [2, 3, 2]
    assert parallel.split(eps, 10) == [(k,) for k in eps]
    assert parallel.eta_line(2, 6, started=0.0, now=30.0) == "2/6 episodes done, ETA 1:00"
