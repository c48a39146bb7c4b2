"""No warning floods, no stray files, no timers nobody reads: settotalmass, MUJOCO_LOG.TXT, mjcb_time."""

import os
import subprocess
import sys
import warnings

import mujoco
import numpy as np

import envs
from envs.half_cheetah import compile_without_settotalmass
from envs.task import gymnasium_asset

ALL_TASKS = ["Swimmer-v5", "Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"]


def _struct_fields(obj):
    return {n: getattr(obj, n) for n in dir(obj) if not n.startswith("_") and not callable(getattr(obj, n))}


def test_half_cheetah_masses_equal_stock_compile(capfd):
    xml = gymnasium_asset("half_cheetah.xml").read_text()
    assert 'settotalmass="14"' in xml
    stock = mujoco.MjModel.from_xml_string(xml)  # warns: the reference we must match
    assert "settotalmass" in "".join(capfd.readouterr())
    ours = compile_without_settotalmass(xml)
    assert "settotalmass" not in "".join(capfd.readouterr())
    assert np.isclose(ours.body_mass.sum(), 14.0)
    arrays = [n for n in dir(stock) if isinstance(getattr(stock, n, None), np.ndarray)]
    assert "body_mass" in arrays and "body_inertia" in arrays and "body_subtreemass" in arrays
    for name in arrays:
        assert np.array_equal(getattr(stock, name), getattr(ours, name), equal_nan=True), name
    for part in ("opt", "stat"):
        a, b = _struct_fields(getattr(stock, part)), _struct_fields(getattr(ours, part))
        for key in a:
            assert np.array_equal(np.asarray(a[key]), np.asarray(b[key])), f"{part}.{key}"


def test_no_log_file_and_no_warnings(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for task_id in ALL_TASKS:
            vec = envs.make_vec(task_id, 2, threads=1)
            vec.reset(seed=0)
            for _ in range(5):
                vec.step(vec.action_space.sample())
            vec.close()
        # a divergence makes MuJoCo warn (on the console, once): still no log file
        pool = envs.make_pool("HalfCheetah-v5", 2, threads=1)
        pool.reset([0, 1])
        pool.sims.qpos[1, 2] = np.inf
        pool.step(np.zeros((2, pool.act_dim)))
        assert pool.info()["physics_warning"].tolist() == [False, True]
        pool.close()
    out, err = capfd.readouterr()
    assert "settotalmass" not in out + err
    assert [str(w.message) for w in caught] == []
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert os.listdir(tmp_path) == []


_TIMER_PROBE = """
import mujoco, numpy as np
import envs
from envs.task import gymnasium_asset
model = mujoco.MjModel.from_xml_path(str(gymnasium_asset("hopper.xml")))
data = mujoco.MjData(model)
data.ctrl[:] = 0.5
mujoco.mj_step(model, data, 50)
print(data.timer[mujoco.mjtTimer.mjTIMER_STEP].number, data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration)
print(*data.qpos)
"""


def _probe_timers(keep: str | None):
    env = {k: v for k, v in os.environ.items() if k != "HAN_MUJOCO_TIMERS"}
    if keep is not None:
        env["HAN_MUJOCO_TIMERS"] = keep
    out = subprocess.run([sys.executable, "-c", _TIMER_PROBE], capture_output=True, text=True, env=env, check=True)
    counts, qpos = out.stdout.splitlines()[:2]
    number, duration = counts.split()
    return int(number), float(duration), qpos


def test_importing_envs_stops_mujocos_timers_and_the_physics_stays_the_same():
    """After `import envs` MuJoCo still counts its stages but reads no clock (the bindings' timer
    callback is cleared); HAN_MUJOCO_TIMERS=1 keeps the clock. The trajectory is the same either way."""
    number, duration, qpos = _probe_timers(None)
    assert number == 50 and duration == 0.0
    kept_number, kept_duration, kept_qpos = _probe_timers("1")
    assert kept_number == 50 and kept_duration > 0.0
    assert qpos == kept_qpos
