"""DataSimulations (state rows, one MjData per thread) against one MjData per simulation."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import envs
from envs.simulators import DataSimulations


def _models(legs):
    task = envs.task_class("han/AntMutilated-v0")(legs=legs)
    return task.build_models(6, np.arange(6))


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("legs", [["none"], ["none", "FR", "FL"]])
def test_rows_give_the_bits_of_one_mjdata_per_simulation(threads, legs):
    rng = np.random.default_rng()
    models = _models(legs)
    n = 6
    sims = DataSimulations(models, n, threads, rne_post_constraint=True)
    own_models = [models[i % len(models)] for i in range(n)]
    datas = [mujoco.MjData(m) for m in own_models]
    outputs = ("xpos", "cfrc_ext", "ncon", "qacc")
    try:
        for name in outputs:
            sims.array(name)

        def check(ids):
            for i in range(n) if ids is None else ids:
                d = datas[i]
                assert sims.qpos[i].tobytes() == d.qpos.tobytes() and sims.qvel[i].tobytes() == d.qvel.tobytes()
                assert sims.time[i] == d.time
                for name in outputs:
                    assert sims.array(name)[i].tobytes() == np.asarray(getattr(d, name)).tobytes(), name

        def reset(ids):
            sims.reset(ids)
            qpos = np.stack([own_models[i].qpos0 for i in ids]) + rng.uniform(-0.1, 0.1, (len(ids), sims.qpos.shape[1]))
            qvel = rng.normal(0, 0.1, (len(ids), sims.qvel.shape[1]))
            sims.qpos[ids], sims.qvel[ids] = qpos, qvel
            for i, q, v in zip(ids, qpos, qvel):
                mujoco.mj_resetData(own_models[i], datas[i])
                datas[i].qpos[:], datas[i].qvel[:] = q, v
            assert len(sims.forward(ids)) == 0
            for i in ids:
                mujoco.mj_forward(own_models[i], datas[i])  # cfrc_ext stays the reset's zeros

        reset(np.arange(n))
        check(None)
        contacts = False
        for t in range(40):
            ids = None if t % 5 else np.array([1, 4])
            stepped = range(n) if ids is None else ids
            actions = rng.uniform(-1, 1, (len(stepped), sims.ctrl.shape[1]))
            if ids is None:
                sims.ctrl[...] = actions
            else:
                sims.ctrl[ids] = actions
            assert len(sims.step(ids, 5)) == 0
            for i, a in zip(stepped, actions):
                datas[i].ctrl[:] = a
                mujoco.mj_step(own_models[i], datas[i], 5)
                mujoco.mj_rnePostConstraint(own_models[i], datas[i])
            check(None)
            contacts = contacts or bool(sims.array("cfrc_ext").any())
            if t == 17:
                reset(np.array([0, 3, 5]))
                check(None)
            if t == 23:  # a forward of the state as it is leaves cfrc_ext as the step left it
                assert len(sims.forward(np.array([2]))) == 0
                mujoco.mj_forward(own_models[2], datas[2])
                check(None)
        assert contacts  # the comparison covered contact forces
    finally:
        sims.close()


def test_outputs_are_read_only_and_models_must_share_a_layout():
    models = _models(["none"])
    sims = DataSimulations(models, 2, 1, rne_post_constraint=True)
    try:
        with pytest.raises(ValueError):
            sims.array("xpos")[0, 0, 0] = 1.0
    finally:
        sims.close()
    with envs.make_pool("Hopper-v5", 1, threads=1) as pool:
        hopper = pool.models[0]
    with pytest.raises(ValueError, match="share one state layout"):
        DataSimulations([models[0], hopper], 2, 1, rne_post_constraint=True)


def test_a_simulation_in_which_mujoco_raises_keeps_its_row_and_the_others_step_on():
    # an arena too small for the contacts' constraints: mj_step raises once the feet touch down;
    # which simulations raise, and when, is what one MjData each gives, at 1 and 2 threads (the
    # thread's MjData is replaced after an error: MuJoCo leaves it midway)
    from envs.task import gymnasium_asset

    xml = (
        gymnasium_asset("ant.xml")
        .read_text()
        .replace('<mujoco model="ant">', '<mujoco model="ant"><size memory="6K"/>')
    )
    model = mujoco.MjModel.from_xml_string(xml)
    n = 4
    for threads in (1, 2):
        rng = np.random.default_rng()
        sims = DataSimulations([model], n, threads, rne_post_constraint=True)
        datas = [mujoco.MjData(model) for _ in range(n)]
        try:
            sims.array("cfrc_ext")
            sims.reset(None)
            assert len(sims.forward(None)) == 0
            for d in datas:
                mujoco.mj_forward(model, d)
            raised = set()
            for _ in range(20):
                actions = rng.uniform(-1, 1, (n, model.nu))
                actions[0] = 0.0  # one simulation at rest
                sims.ctrl[...] = actions
                before = sims._state.copy()
                failed = set(sims.step(None, 5).tolist())
                for i, d in enumerate(datas):
                    if i in raised:
                        continue
                    d.ctrl[:] = actions[i]
                    try:
                        mujoco.mj_step(model, d, 5)
                        mujoco.mj_rnePostConstraint(model, d)
                    except mujoco.FatalError:
                        assert i in failed
                        raised.add(i)
                        continue
                    assert i not in failed
                    assert sims.qpos[i].tobytes() == d.qpos.tobytes()
                    assert sims.array("cfrc_ext")[i].tobytes() == d.cfrc_ext.tobytes()
                for i in failed:  # as the batch's: the state it had before the call
                    assert sims._state[i].tobytes() == before[i].tobytes()
            assert raised  # the test met MuJoCo's error
        finally:
            sims.close()
