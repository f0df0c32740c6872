"""The reference runs of the simulation loop: eight short runs (both runners; no noise, in-phase
sensor noise, white torque noise held at the control rate and large enough to fell both runners,
white torque noise redrawn every physics step) whose recorded arrays are hashed, so a change to
the loop (`simulation.runner.simulate`) can be shown to leave every trajectory bit-identical
(EXPECTED_SHA256 below; tests/simulation/test_reference_runs.py and bench/simulate.py check
them).

    python -m research.reference_runs                    # print the hashes as JSON
    python -m research.reference_runs --without-avx512   # as a CPU without AVX-512 computes them

The second form runs the loop in a child process with NumPy's AVX-512 code paths switched off
(`NPY_DISABLE_CPU_FEATURES`), which reproduces the bits of machines that lack them: that is how
ALSO_SEEN_SHA256 is recorded on one machine, and how the test checks both kinds of CPU. A machine
without AVX-512 cannot compute the other kind's bits: runs recorded on one are listed in
UNRECORDED_ON_AVX512 until a machine with AVX-512 records them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simulation.limits.trials import StabilityConfig, run_seed, seed_setup
from simulation.noise.injection import NoisePerturbation
from simulation.runner.simulate import Trajectory


@dataclass(frozen=True)
class ReferenceRun:
    runner: str
    noise: str | None  # None: the unperturbed run
    injection: str
    amplitude: float  # rad (sensor) or N m (torque) peak-to-peak on the reference DOF
    resample_hz: float
    seed: int

    @property
    def name(self) -> str:
        if self.noise is None:
            return f"{self.runner}/none"
        return f"{self.runner}/{self.noise}/{self.injection}/{self.resample_hz:g}hz"


REFERENCE_RUNS: tuple[ReferenceRun, ...] = tuple(
    run
    for runner in ("male", "female")
    for run in (
        ReferenceRun(runner, None, "sensor", 0.0, 30.0, 3),
        ReferenceRun(runner, "in_phase_sine", "sensor", 0.6, 30.0, 4),
        # Large enough that both runners fall (male 1.78 s, female 1.01 s): the fall check's
        # step is part of what must not move.
        ReferenceRun(runner, "white", "torque", 600.0, 30.0, 5),
        ReferenceRun(runner, "white", "torque", 150.0, 900.0, 6),
    )
)
HORIZON_S = 3.0
WARMUP_S = 1.0
# The hashes of the runs, recorded with this MuJoCo (the params files refuse another); the test
# and bench/simulate.py compare against them.
EXPECTED_MUJOCO = "4.0.0"
# Runs whose bits differ between machines with the same packages: another accepted hash each, with
# the machine it was recorded on. A run can differ between x86 machines with and without AVX-512
# (NumPy's float64 trigonometry takes other code paths there).
ALSO_SEEN_SHA256: dict[str, tuple[str, ...]] = {
    # CPUs with AVX2 and FMA, no AVX-512 (the in-phase noise's sines): seen on an AMD EPYC,
    # reproduced by --without-avx512.
    "male/in_phase_sine/sensor/30hz": (
        "f2887e76f61ab5717875bf3c0525362c1fea08b49a051703e09dc57320651cb7",),
}


# Runs whose bits on a CPU with AVX-512 have not been recorded since their runner's params last
# changed: their hash in EXPECTED_SHA256 is the one a CPU without AVX-512 computes (recorded on
# such a machine, where --without-avx512 has nothing to switch off). On a machine with AVX-512 the
# test checks these runs through hashes_without_avx512 only; record the AVX-512 hash there with
# `python -m research.reference_runs` (beside the other in ALSO_SEEN_SHA256 if they differ) and
# drop the run from this set. The in-phase runs are the ones whose bits have differed between the
# two kinds; every other run has given one hash on both.
UNRECORDED_ON_AVX512: frozenset[str] = frozenset()


def recorded_for_this_cpu(name: str) -> bool:
    """Whether run `name` has a recorded hash for this machine's kind of CPU."""
    return not (name in UNRECORDED_ON_AVX512 and machine_has_avx512())


def accepted_sha256(name: str) -> tuple[str, ...]:
    """The hashes a run may have: the recorded one and any seen on other machines."""
    return (EXPECTED_SHA256[name], *ALSO_SEEN_SHA256.get(name, ()))
EXPECTED_SHA256 = {
    "male/none":
        "149a9789244983a469b381694d8e46ee3739c839d281fd22603f7ec5a9139119",
    "male/in_phase_sine/sensor/30hz":
        "c87bae8dd59a931399e1b644932dae30b2f12002ddbf68ef3b044f037c4165c4",
    "male/white/torque/30hz":
        "ad087bbc84a6035bb928fce0d647b088dae4d9f4149eaf444aaec7bca58d2f08",
    "male/white/torque/900hz":
        "20759a486b73fe6368b9167a2d56af1f705f3ee9d125a4d58a1529838f332dbc",
    "female/none":
        "2c915b929a3ddfb92c985ad41e75204546aea2bff2037cced92079bd0d56cc9f",
    "female/in_phase_sine/sensor/30hz":
        "c104972960b64dc58a459e2935735cc9d8961591cb0b93902ca82d5b0ba9dece",
    "female/white/torque/30hz":
        "ccb85b8e3da1e4dcadf7e076efc425985eee3c869fd8548b36aff76863c81203",
    "female/white/torque/900hz":
        "ad4a81a38f34453de25a1d3cdafd99c6a583f5b62b600cc7a76bd7114f28df94",
}


def trajectory_sha256(tr: Trajectory) -> str:
    """Every array the run records and its outcome, hashed byte for byte."""
    h = hashlib.sha256()
    for arr in (tr.times_s, tr.qpos, tr.qvel, tr.foot_force_n, tr.cycle_u, tr.arm_desired_rad):
        a = np.ascontiguousarray(arr)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    h.update(repr((tr.fell, tr.fell_at_s, tr.fall_reason, tr.touchdowns)).encode())
    return h.hexdigest()


def run_reference(run: ReferenceRun) -> Trajectory:
    config = StabilityConfig(
        runner=run.runner,
        noise=run.noise or "white",
        injection=run.injection,
        resample_hz=run.resample_hz,
        seeds=(run.seed,),
        horizon_s=HORIZON_S,
        warmup_s=WARMUP_S,
    )
    if run.noise is None:
        return run_seed(config, run.seed, None, record=True)
    setup = seed_setup((config, run.seed))
    if setup.noise is None:
        raise RuntimeError(f"{run.name}: the unperturbed run fell; pick another seed")
    perturbation = NoisePerturbation(setup.noise, run.injection, run.amplitude)
    return run_seed(config, run.seed, perturbation, record=True)


def reference_hashes() -> dict[str, str]:
    return {run.name: trajectory_sha256(run_reference(run)) for run in REFERENCE_RUNS}


def numpy_avx512_targets() -> list[str]:
    """NumPy's runtime-dispatched targets that use AVX-512 (their names change between NumPy
    versions: AVX512F, AVX512_SKX ... in 2.2, X86_V4, AVX512_ICL ... in 2.4)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__

    return [t for t in __cpu_dispatch__ if "AVX512" in t or t == "X86_V4"]


def machine_has_avx512() -> bool:
    from numpy._core._multiarray_umath import __cpu_features__

    return bool(__cpu_features__.get("AVX512F"))


def hashes_without_avx512() -> dict[str, str]:
    """The reference hashes computed in a child process whose NumPy skips its AVX-512 paths."""
    env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=" ".join(numpy_avx512_targets()))
    out = subprocess.run(
        [sys.executable, "-m", "research.reference_runs"],
        env=env, capture_output=True, text=True, check=False,
        cwd=Path(__file__).resolve().parents[1],  # the repository root, whatever the caller's
    )
    if out.returncode != 0:
        raise RuntimeError(f"the reference runs without AVX-512 failed:\n{out.stderr}")
    return json.loads(out.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--without-avx512", action="store_true",
                        help="compute the hashes as a CPU without AVX-512 does")
    args = parser.parse_args(argv)
    hashes = hashes_without_avx512() if args.without_avx512 else reference_hashes()
    json.dump(hashes, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
