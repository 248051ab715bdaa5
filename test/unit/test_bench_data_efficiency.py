"""bench/bench_data_efficiency.py refuses a run that would measure nothing before it collects or
trains anything."""
import pytest

from bench import bench_data_efficiency as bench


def test_no_sim_and_no_real_together_are_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        bench.main(["--no-sim", "--no-real"])
    assert exc.value.code == 2
    assert "leaves nothing to measure" in capsys.readouterr().err


def test_no_sim_without_the_shared_trials_is_refused(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(bench, "SHARED", tmp_path / "mit_push")   # no train/ there
    monkeypatch.setattr(bench, "sim_pushes", lambda *a, **k: pytest.fail("collected pushes"))
    with pytest.raises(SystemExit) as exc:
        bench.main(["--no-sim"])
    assert exc.value.code == 2
    assert "MIT Push trials are not here" in capsys.readouterr().err
