"""Unit tests of push_models.io: one self-describing file, bit-identical round trips, and one
clear ModelFileError per kind of bad file (no code from a file ever runs)."""
import builtins
import json
import os

import numpy as np
import pytest
import torch

from push_models.emdn import EMDNConfig, EnsembleMDN
from push_models.gp import GPConfig
from push_models.io import FORMAT_VERSION, ModelFileError, load_model, read_model_file, save_model
from push_models.physics import PhysicsConfig, PhysicsModel
from push_models.synthetic import SyntheticPushWorld
from push_models.training import train_emdn, train_gp

WORLD = SyntheticPushWorld(rotation="torque")
META = {"bags": ["run1.mcap"], "sha256": ["ab" * 32], "n_transitions": 60,
        "held_out": {"rmse": [0.1]}}


@pytest.fixture(scope="module")
def data():
    return WORLD.sample(60, np.random.default_rng(0)), WORLD.sample(50, np.random.default_rng(1))


def _inputs(d):
    return (torch.tensor(d["states"], dtype=torch.float32),
            torch.tensor(d["actions"], dtype=torch.float32))


def _assert_same_predictions(a, b, s, u):
    pa, pb = a.predict(s, u), b.predict(s, u)
    for name in ("mean", "sigma", "sigma_epistemic", "uncertainty"):
        assert torch.equal(getattr(pa, name), getattr(pb, name)), name


def test_emdn_round_trip_is_bit_identical(tmp_path, data):
    train, test = data
    model, _ = train_emdn(train["states"], train["actions"], train["next_states"],
                          EMDNConfig(n_members=3, hidden=(8, 8), n_mixtures=2, epochs=3, seed=2))
    path = save_model(model, tmp_path / "m.pt", metadata=META)
    loaded = load_model(path)
    assert isinstance(loaded, EnsembleMDN) and loaded.config == model.config
    _assert_same_predictions(model, loaded, *_inputs(test))
    assert loaded.metadata["bags"] == META["bags"]
    assert loaded.metadata["n_transitions"] == 60 and loaded.metadata["epochs"] == 3
    info = read_model_file(path)
    assert info["type"] == "emdn" and info["format_version"] == FORMAT_VERSION
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary left behind


@pytest.mark.parametrize("sparse", [False, True])
def test_gp_round_trip_is_bit_identical(tmp_path, data, sparse):
    train, test = data
    cfg = GPConfig(training_iters=5, sparse_threshold=40 if sparse else 2000, n_inducing=16,
                   svgp_epochs=2, svgp_batch_size=30)
    model, _ = train_gp(train["states"], train["actions"], train["next_states"], cfg)
    assert model.sparse == sparse
    loaded = load_model(save_model(model, tmp_path / "gp.pt"))
    assert loaded.sparse == sparse and loaded.config == model.config
    _assert_same_predictions(model, loaded, *_inputs(test))


def test_physics_round_trip(tmp_path):
    model = PhysicsModel(PhysicsConfig(max_push_length=0.06, uncertainty_samples=3))
    loaded = load_model(save_model(model, tmp_path / "phys.pt", metadata={"note": "baseline"}))
    assert isinstance(loaded, PhysicsModel) and loaded.config == model.config
    assert loaded.metadata == {"note": "baseline"}


def test_untrained_emdn_saves_and_overwrite_is_atomic(tmp_path):
    model = EnsembleMDN(EMDNConfig(n_members=2, hidden=(4,)))
    path = save_model(model, tmp_path / "m.pt")
    before = path.read_bytes()
    with pytest.raises(TypeError, match="JSON"):
        save_model(model, path, metadata={"bad": object()})
    assert path.read_bytes() == before  # the failed save left the old file intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]


# ---------------------------------------------------------------- bad files
def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="no such file"):
        load_model(tmp_path / "absent.pt")


def test_truncated_and_garbage_files(tmp_path):
    good = save_model(EnsembleMDN(EMDNConfig(n_members=2, hidden=(4,))), tmp_path / "good.pt")
    data = good.read_bytes()
    for name, content in (("half.pt", data[: len(data) // 2]), ("tail.pt", data[:-40]),
                          ("empty.pt", b""), ("noise.pt", os.urandom(2000))):
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(ModelFileError, match="truncated or corrupt"):
            load_model(bad)


def test_not_a_push_model(tmp_path):
    p = tmp_path / "weights.pt"
    torch.save({"w": torch.zeros(3)}, p)
    with pytest.raises(ModelFileError, match="not a push model"):
        load_model(p)
    torch.save([torch.zeros(3)], p)
    with pytest.raises(ModelFileError, match="not a push model"):
        load_model(p)


def _payload(**overrides):
    d = {"format": "push_model", "format_version": FORMAT_VERSION, "type": "physics",
         "config": json.dumps(PhysicsConfig().to_dict()), "metadata": "{}", "tensors": {}}
    d.update(overrides)
    return d


def test_unknown_type_and_newer_version(tmp_path):
    p = tmp_path / "m.pt"
    torch.save(_payload(), p)
    assert isinstance(load_model(p), PhysicsModel)  # the hand-made payload itself is valid
    torch.save(_payload(type="transformer"), p)
    with pytest.raises(ModelFileError, match="unknown model type 'transformer'"):
        load_model(p)
    torch.save(_payload(format_version=FORMAT_VERSION + 1), p)
    with pytest.raises(ModelFileError, match="newer"):
        load_model(p)
    torch.save(_payload(config=json.dumps({"warp_drive": 1})), p)
    with pytest.raises(ModelFileError, match="do not fit"):
        load_model(p)


class _Exploit:
    """Pickles to a call of exec: loading it with plain pickle would create the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (builtins.exec, (f"open({self.marker!r}, 'w').write('ran')",))


def test_a_pickle_with_code_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.pt"
    torch.save(_payload(metadata=_Exploit(marker)), p)
    with pytest.raises(ModelFileError, match="refused"):
        load_model(p)
    assert not marker.exists()
    assert issubclass(ModelFileError, ValueError)
