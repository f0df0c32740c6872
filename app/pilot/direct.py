"""Pilot runs without a server: the same ordering and assignment code the enrolment runs
(`app.participation.sequence`: least-filled counterbalancing rows, catch insertion, shown orders,
catch positions), the same observers, and rows in the long format of `trials.csv`, so that many
runs of a design cost seconds. Participants complete one after another, so each takes the
least-filled row given those before it, as the server would assign them."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.participation.sequence import (
    catch_position_of,
    choose_orders,
    plan_trials,
    shown_positions,
)
from app.pilot.observers import ObserverSpec, answer_position, draw_observer


@dataclass(frozen=True)
class SetInfo:
    """What the pilot needs of a stimulus set: its levels' amplitudes and whether it has a
    catch clip (level N)."""
    amplitudes_rad: tuple[float, ...]  # per level 0..N-1, rad peak-to-peak on the reference DOF
    has_catch: bool

    @property
    def n_levels(self) -> int:
        return len(self.amplitudes_rad)


def participant_rng(seed: int, run: int, participant: int) -> np.random.Generator:
    """One stream per (seed, run, participant), so a participant's answers do not depend on
    the order requests are served in."""
    return np.random.default_rng(np.random.SeedSequence([seed, run, participant]))


def simulate_run(plan: Mapping[str, Any], sets: Mapping[str, SetInfo], spec: ObserverSpec,
                 n_participants: int, *, seed: int, run: int) -> list[dict[str, Any]]:
    """One simulated study: every participant's trials as long-format rows (the columns the
    analysis reads), the study's catch exclusion (`max_failed_catch`) applied."""
    loads: dict[str, Counter[int]] = {b["name"]: Counter() for b in plan["blocks"]}
    max_failed = plan.get("max_failed_catch")
    rows: list[dict[str, Any]] = []
    for i in range(n_participants):
        token = f"pilot-{seed}-{run}-{i}"
        rng = participant_rng(seed, run, i)
        observer = draw_observer(spec, rng)
        chosen = choose_orders(
            dict(plan), token,
            lambda block, n_rows: [loads[block][r] for r in range(n_rows)])
        for block, (row, _sequence) in chosen.items():
            loads[block][row] += 1
        planned = plan_trials(dict(plan), {b: seq for b, (_r, seq) in chosen.items()})
        mine: list[dict[str, Any]] = []
        failed = 0
        for index, p in enumerate(planned):
            info = sets[p.set_id]
            levels = list(range(info.n_levels))
            catch_flags = [False] * info.n_levels
            if p.catch_kind == "generated":
                levels.append(info.n_levels)
                catch_flags.append(True)
            shown = shown_positions(len(levels), p.display_order, token, index)
            shown_levels = [levels[k] for k in shown]
            shown_catch = [catch_flags[k] for k in shown]
            about = catch_position_of(p.catch_kind, shown_catch, token, index)
            position = answer_position(
                observer, kind=p.kind, catch_kind=p.catch_kind, levels=shown_levels,
                is_catch=shown_catch, catch_position=about, set_name=p.set_name,
                block=p.block, n_levels=info.n_levels, rng=rng)
            level = shown_levels[position]
            passed = None
            if p.kind == "catch":
                picked = position == about
                passed = picked if p.catch_kind == "instructed" else not picked
                failed += not passed
            mine.append({
                "participant": f"P{i + 1:04d}", "block": p.block, "trial_index": index,
                "kind": p.kind, "slot": p.slot, "set": p.set_name, "set_id": p.set_id,
                "chosen_level": level, "chosen_position": position,
                "amplitude_rad_p2p": (info.amplitudes_rad[level] if level < info.n_levels
                                      else None),
                "catch_kind": p.catch_kind, "catch_passed": passed,
            })
        excluded = max_failed is not None and failed > int(max_failed)
        for r in mine:
            r["excluded"] = excluded
        rows += mine
    return rows
