import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics, workspace


def test_home_is_usable_and_central(preset):
    home = workspace.home_position(preset)
    assert home[0] == 0 and home[1] == 0 and home[2] > 0
    assert workspace.usable(preset, home)
    assert kinematics.det_Ar(preset, home) < 0  # the working mode of the presets


def test_optimized_workspace_is_larger_than_original_like_fig_12():
    orig = workspace.sample(FalconParams.preset("original"), spacing=0.006)
    opt = workspace.sample(FalconParams.preset("optimized"), spacing=0.006)
    eo, ep = orig.extents(), opt.extents()
    for axis in "xyz":
        assert ep[axis][1] - ep[axis][0] > eo[axis][1] - eo[axis][0]
    assert opt.volume > 2.5 * orig.volume
    # same order as the thesis's Fig 12b numbers (about 0.2 m across for the original)
    assert 0.15 < eo["x"][1] - eo["x"][0] < 0.25
    assert eo["z"][0] >= 0 and ep["z"][0] >= 0
    assert np.isnan(orig.manipulability[~orig.mask]).all()
    assert (orig.manipulability[orig.mask] > 0).all()


def test_usable_excludes_the_mirror_behind_the_base_and_the_other_mode(preset):
    home = workspace.home_position(preset)
    mirror = home * np.array([1, 1, -1])
    assert kinematics.inverse(preset, mirror).reachable  # a kinematic solution exists ...
    assert not workspace.usable(preset, mirror)  # ... but it is not workspace


def test_infeasible_design_is_a_clear_error():
    tiny = FalconParams(a=0.01, b=0.01, r=0.2)
    with pytest.raises(ValueError, match="no usable point on the z axis"):
        workspace.home_position(tiny)
