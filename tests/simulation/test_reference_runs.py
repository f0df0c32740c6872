"""The simulation loop's eight reference runs are bit-identical to the loop they were recorded
with: a faster loop (`simulation.runner.simulate`) must not move a single bit of any recorded array,
the fall included. The hashes belong to the pinned MuJoCo (the params files refuse another)."""

from __future__ import annotations

import mujoco
import pytest

from research.reference_runs import REFERENCE_RUNS, run_reference, trajectory_sha256

EXPECTED_MUJOCO = "4.0.0"
EXPECTED_SHA256 = {
    "male/none":
        "d5a00e4c43bcf854d0e8448f5d63dfed7769699831902e75bc11986e47c4db04",
    "male/in_phase_sine/sensor/30hz":
        "0e131919c1e63a28a09737234d351cb3582ca459207b3ae051c2743b0cd3e46c",
    "male/white/torque/30hz":
        "cedc8ffbb6e63e3ef24b85010754311650c65794f981a03b8e134829c2426f8c",
    "male/white/torque/900hz":
        "eb9d0d50a92213f45e16f1d6205c3e0b9e543074ee3284dbb11cceca21a7f678",
    "female/none":
        "b0a42731903763b86e288fe54e3fdd5c1a44df44cfe98a889e4f9f8a01166210",
    "female/in_phase_sine/sensor/30hz":
        "e0d326043762d51c4a478f9c4b766bdec2204ea9229ad18da33c62e67cf97054",
    "female/white/torque/30hz":
        "aa663235786323906e2a048f8a1a344513b41404a1bb90dd771439098614026b",
    "female/white/torque/900hz":
        "bce20a5a3036111fa4a2dc4b3f214bcfa8a0b1ddc61a403225b4cdaff7c6e48d",
}


def test_every_reference_run_has_a_hash():
    assert sorted(r.name for r in REFERENCE_RUNS) == sorted(EXPECTED_SHA256)


@pytest.mark.parametrize("run", REFERENCE_RUNS, ids=lambda r: r.name)
def test_reference_run_is_bit_identical(run):
    if mujoco.__version__ != EXPECTED_MUJOCO:
        pytest.fail(f"the hashes were recorded with MuJoCo {EXPECTED_MUJOCO}, "
                    f"this is {mujoco.__version__}")
    assert trajectory_sha256(run_reference(run)) == EXPECTED_SHA256[run.name]
