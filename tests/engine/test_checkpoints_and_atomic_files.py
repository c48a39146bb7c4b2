"""Checkpoints without pickle and the atomic writer: round trips, crashes mid-write, refused payloads, RNG state."""

import json
import os
import zipfile

import numpy as np
import pytest

from engine import checkpoint as ckpt


def sample_arrays():
    return {
        "genome": np.linspace(-1.0, 1.0, 7),
        "obs/mean": np.arange(4, dtype=np.float32),
        "counts": np.array([1, 2, 3], dtype=np.int64),
        "mask": np.array([True, False]),
        "scalar": np.array(3.5),
        "empty": np.zeros((0, 0)),
    }


def sample_meta():
    return {
        "generation": 12,
        "best_fitness": -np.inf,
        "nan_value": float("nan"),
        "note": "ünïcode",
        "nested": {"seed": 2**100 + 7, "flag": True, "none": None, "list": [1, 2.5, "x"]},
    }


def assert_arrays_equal(loaded, expected):
    assert set(loaded) == set(expected)
    for key, value in expected.items():
        assert loaded[key].dtype == value.dtype, key
        assert loaded[key].shape == value.shape, key
        np.testing.assert_array_equal(loaded[key], value)


def test_round_trip_with_and_without_suffix(tmp_path):
    path = tmp_path / "run" / "latest"
    written = ckpt.save_checkpoint(path, sample_arrays(), sample_meta())
    assert written == tmp_path / "run" / "latest.npz"
    for name in (path, written, str(written)):
        arrays, meta = ckpt.load_checkpoint(name)
        assert_arrays_equal(arrays, sample_arrays())
        assert meta["generation"] == 12 and meta["best_fitness"] == -np.inf
        assert np.isnan(meta["nan_value"])
        assert meta["nested"] == {"seed": 2**100 + 7, "flag": True, "none": None, "list": [1, 2.5, "x"]}
        assert meta["note"] == "ünïcode"
    assert ckpt.load_checkpoint_meta(path)["generation"] == 12
    assert ckpt.checkpoint_exists(path) and not ckpt.checkpoint_exists(tmp_path / "nothing")


def test_json_sidecar_is_standard_json_and_matches_npz(tmp_path):
    import hashlib

    path = tmp_path / "best"
    ckpt.save_checkpoint(path, sample_arrays(), sample_meta())
    text = (tmp_path / "best.json").read_text()
    # Standard JSON: no NaN / Infinity tokens.
    sidecar = json.loads(text, parse_constant=lambda token: pytest.fail(f"non-standard JSON token {token}"))
    assert sidecar["npz_sha256"] == hashlib.sha256((tmp_path / "best.npz").read_bytes()).hexdigest()
    assert sidecar["meta"]["best_fitness"] == {"__float__": "-inf"}
    assert sidecar["arrays"]["counts"] == ["int64", [3]]


def test_crash_mid_write_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "latest"
    ckpt.save_checkpoint(path, {"x": np.ones(3)}, {"generation": 1})
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def crash(*args, **kwargs):
        raise OSError("simulated kill during rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated"):
        ckpt.save_checkpoint(path, {"x": np.zeros(3)}, {"generation": 2})
    monkeypatch.undo()

    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before, "previous files changed or temp files left behind"
    arrays, meta = ckpt.load_checkpoint(path)
    np.testing.assert_array_equal(arrays["x"], np.ones(3))
    assert meta["generation"] == 1


def test_crash_during_data_write_keeps_previous(tmp_path, monkeypatch):
    path = tmp_path / "state.txt"
    ckpt.atomic_write_text(path, "old")

    def crash(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", crash)
    with pytest.raises(OSError, match="disk full"):
        ckpt.atomic_write_text(path, "new")
    monkeypatch.undo()
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["state.txt"]


def test_atomic_write_bytes_creates_parents_and_overwrites(tmp_path):
    path = tmp_path / "a" / "b" / "blob.bin"
    ckpt.atomic_write_bytes(path, b"\x00\x01")
    ckpt.atomic_write_bytes(path, b"\x02")
    assert path.read_bytes() == b"\x02"


def test_loading_never_unpickles(tmp_path):
    # A hand-made npz whose member is an object array: np.load would need pickle to read it.
    evil = tmp_path / "shared.npz"
    np.savez(
        evil, payload=np.array([{"a": 1}, None], dtype=object), **{"__meta_json__": np.frombuffer(b"{}", np.uint8)}
    )
    with pytest.raises(ValueError, match="payload"):
        ckpt.load_checkpoint(evil)
    # A raw pickle renamed to .npz is refused too.
    pickled = tmp_path / "pickled.npz"
    np.save(tmp_path / "obj.npy", np.array([object()], dtype=object), allow_pickle=True)
    os.replace(tmp_path / "obj.npy", pickled)
    with pytest.raises(ValueError):
        ckpt.load_checkpoint(pickled)


def test_save_refuses_object_arrays_and_reserved_keys(tmp_path):
    with pytest.raises(ValueError, match="object"):
        ckpt.save_checkpoint(tmp_path / "c", {"bad": np.array([None], dtype=object)}, {})
    with pytest.raises(ValueError):
        ckpt.save_checkpoint(tmp_path / "c", {"__meta_json__": np.zeros(1)}, {})
    with pytest.raises(TypeError):
        ckpt.save_checkpoint(tmp_path / "c", {}, {"bad": object()})
    assert not list(tmp_path.iterdir())


def test_npz_members_are_plain_npy(tmp_path):
    ckpt.save_checkpoint(tmp_path / "c", sample_arrays(), sample_meta())
    with zipfile.ZipFile(tmp_path / "c.npz") as archive:
        assert all(name.endswith(".npy") for name in archive.namelist())


def test_flatten_unflatten_round_trip_several_components(tmp_path):
    rng = np.random.default_rng(3)
    strategy = {
        "strategy": "simple-es",
        "state": {"mean": rng.normal(size=5), "generation": 4, "best_fitness": -np.inf},
        "rng": ckpt.rng_state(rng),
    }
    normalizer = {"count": 10, "mean": np.zeros(3), "m2": np.ones(3)}
    arrays, scalars = {}, {}
    for prefix, state in (("strategy", strategy), ("obs_norm", normalizer)):
        a, s = ckpt.flatten_state(prefix, state)
        arrays.update(a)
        scalars.update(s)
    assert "strategy/state/mean" in arrays and scalars["strategy/rng/state/state"] > 2**64
    ckpt.save_checkpoint(tmp_path / "c", arrays, {"state": scalars, "generation": 4})
    loaded_arrays, meta = ckpt.load_checkpoint(tmp_path / "c")
    back = ckpt.unflatten_state("strategy", loaded_arrays, meta["state"])
    assert back["strategy"] == "simple-es" and back["state"]["generation"] == 4
    assert back["state"]["best_fitness"] == -np.inf
    np.testing.assert_array_equal(back["state"]["mean"], strategy["state"]["mean"])
    assert back["rng"] == strategy["rng"]
    norm_back = ckpt.unflatten_state("obs_norm", loaded_arrays, meta["state"])
    assert norm_back["count"] == 10
    with pytest.raises(KeyError):
        ckpt.unflatten_state("missing", loaded_arrays, meta["state"])


def test_flatten_rejects_what_it_cannot_store():
    with pytest.raises(TypeError):
        ckpt.flatten_state("x", {"a": [1, 2]})
    with pytest.raises(ValueError):
        ckpt.flatten_state("x", {"a/b": 1})
    arrays, scalars = ckpt.flatten_state("x", {"i": np.int64(3), "f": np.float32(0.5)})
    assert type(scalars["x/i"]) is int and type(scalars["x/f"]) is float


@pytest.mark.parametrize(
    "bit_generator", [np.random.PCG64, np.random.PCG64DXSM, np.random.Philox, np.random.SFC64, np.random.MT19937]
)
def test_rng_state_continues_identically(bit_generator):
    rng = np.random.Generator(bit_generator(123))
    rng.standard_normal(17)
    rng.integers(0, 10, size=3)  # leaves a buffered uint32 in some generators
    state = ckpt.rng_state(rng)
    expected = rng.standard_normal(50)
    restored = ckpt.rng_from_state(state)
    np.testing.assert_array_equal(restored.standard_normal(50), expected)


def test_rng_state_survives_json():
    rng = np.random.default_rng(99)
    rng.random(5)
    state = json.loads(json.dumps(ckpt.rng_state(rng)))
    np.testing.assert_array_equal(ckpt.rng_from_state(state).random(8), rng.random(8))
    with pytest.raises(ValueError, match="bit generator"):
        ckpt.rng_from_state({"bit_generator": "os.system"})
