"""The simulation loop's eight reference runs are bit-identical to the loop they were recorded
with: a faster loop (`simulation.runner.simulate`) must not move a single bit of any recorded array,
the fall included. The hashes belong to the pinned MuJoCo (the params files refuse another); a
run whose bits were seen to differ on another kind of CPU has that machine's hash beside
(`research.reference_runs.ALSO_SEEN_SHA256`); on a machine with AVX-512 the runs are also checked
as a machine without it computes them, so a hash recorded on one kind holds on both. A run whose
AVX-512 bits are not recorded yet (`UNRECORDED_ON_AVX512`) is checked on such a machine by that
second test only."""

from __future__ import annotations

import mujoco
import pytest

from research.reference_runs import (
    ALSO_SEEN_SHA256,
    EXPECTED_MUJOCO,
    EXPECTED_SHA256,
    REFERENCE_RUNS,
    UNRECORDED_ON_AVX512,
    accepted_sha256,
    hashes_without_avx512,
    machine_has_avx512,
    recorded_for_this_cpu,
    run_reference,
    trajectory_sha256,
)


def test_every_reference_run_has_a_hash():
    assert sorted(r.name for r in REFERENCE_RUNS) == sorted(EXPECTED_SHA256)
    assert set(ALSO_SEEN_SHA256) <= set(EXPECTED_SHA256)
    assert set(UNRECORDED_ON_AVX512) <= set(EXPECTED_SHA256)


def require_recorded_mujoco() -> None:
    if mujoco.__version__ != EXPECTED_MUJOCO:
        pytest.fail(f"the hashes were recorded with MuJoCo {EXPECTED_MUJOCO}, "
                    f"this is {mujoco.__version__}")


@pytest.mark.parametrize("run", REFERENCE_RUNS, ids=lambda r: r.name)
def test_reference_run_is_bit_identical(run):
    require_recorded_mujoco()
    if not recorded_for_this_cpu(run.name):
        pytest.skip(f"{run.name}: its AVX-512 bits are not recorded yet (UNRECORDED_ON_AVX512); "
                    "the run is checked as a CPU without AVX-512 computes it, below")
    assert trajectory_sha256(run_reference(run)) in accepted_sha256(run.name)


@pytest.mark.skipif(not machine_has_avx512(),
                    reason="no AVX-512 here: the runs above are already this kind of CPU's")
def test_reference_runs_are_bit_identical_without_avx512():
    require_recorded_mujoco()
    hashes = hashes_without_avx512()
    assert sorted(hashes) == sorted(EXPECTED_SHA256)
    wrong = {name: h for name, h in hashes.items() if h not in accepted_sha256(name)}
    assert not wrong, f"hashes a CPU without AVX-512 computes and none accepted: {wrong}"
