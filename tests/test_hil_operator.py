"""The operator's hand on the co-simulation: an external force on the MuJoCo plant's platform
(``xfrc_applied``, as on SimBackend), which the firmware only sees through the encoders."""

import mujoco
import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.hil import CoSimulation, CoSimulationError, build_cosim
from falcon_twin.model import ModelIndex, build, names

PARAMS = FalconParams.preset("original")


@pytest.fixture(scope="module", autouse=True)
def built():
    try:
        build_cosim()
    except Exception as exc:  # missing Debian packages: say which, never pass silently
        pytest.fail(f"firmware/co-simulation build failed (make test installs the toolchain): "
                    f"{exc}")


def _replay(history, force):
    m = build(PARAMS).compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
    idx = ModelIndex.of(m)
    d.xfrc_applied[idx.platform_body, :3] = force
    out = []
    for _, duty, _theta in history:
        d.ctrl[:] = duty
        mujoco.mj_step(m, d)
        out.append(d.qpos[idx.motor_qpos].copy())
    return np.array(out)


def test_external_force_is_the_plants_xfrc_applied():
    force = np.array([3.0, -2.0, 4.0])  # N, a hand pushing the platform
    cosim = CoSimulation(PARAMS)
    cosim.record = True
    with pytest.raises(CoSimulationError, match="not started"):
        cosim.apply_force(force)
    with cosim:
        with pytest.raises(ValueError, match="finite"):
            cosim.apply_force([1.0, np.nan, 0.0])
        cosim.apply_force(force)
        for _ in range(300):  # 0.3 s, the firmware idle (no host): motors off
            cosim.step()
        pushed = np.array([h[2] for h in cosim.history])
    # the co-simulated plant is plain MuJoCo with that force on the platform body, exactly
    np.testing.assert_array_equal(_replay(cosim.history, force), pushed)
    # and the force matters: without it the legs end elsewhere
    free = _replay(cosim.history, np.zeros(3))
    assert np.abs(free[-1] - pushed[-1]).max() > 0.01  # rad
