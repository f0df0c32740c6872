"""What a study asks of each participant, from its study file alone: the trial sequence of each
block (main slots in their counterbalanced order, catch trials inserted after ordering), the order
tables, the expected time and what the videos weigh where the sets are already built."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from app.experiments.orders import design
from app.experiments.pair_schedules import screens_per_set
from app.experiments.study_file import Block, Catch, Study
from simulation.core.manifest import MANIFEST_NAME

# The expected time assumes each video of a trial is watched once to its end and the answer takes
# this long; consent, instructions and the end page take the fixed overhead.
ANSWER_S = 20.0
OVERHEAD_S = 120.0
BREAK_S = 60.0


@dataclass(frozen=True)
class PlannedTrial:
    block: str
    kind: str  # "main" or "catch"
    set_name: str | None  # the main trial's set, or a generated catch trial's source set
    slot: int | None  # the main trial's slot in its block (a repeat has its own slot)
    catch_kind: str | None = None
    videos: int | None = None  # a comparison or rating screen's videos (None: the whole set)


@dataclass(frozen=True)
class BlockPlan:
    block: Block
    rows: list[list[int]]  # the order table: one row per counterbalancing sequence

    def screens(self, n_levels: int | None) -> list[int | None]:
        """Per screen of one named set, its videos: one screen of the whole set for pick_one;
        the schedule's pairs, triples or rating screens otherwise (one screen while the set's
        levels are unknown)."""
        b = self.block
        if b.task == "pick_one" or n_levels is None:
            return [None]
        count = screens_per_set(b.task, n_levels, b.schedule, b.pairs_per_participant,
                                b.per_screen, b.trials_per_run)
        if b.task == "adjust":
            return [n_levels]
        if b.task == "detect":
            return [2] * count
        if b.task == "rate":
            full, rest = divmod(n_levels, b.per_screen)
            return [b.per_screen] * full + ([rest] if rest else [])
        return [2 if b.task == "ab" else 3] * count

    def sequence(self, row: list[int], catch: tuple[Catch, ...], done_before: int = 0,
                 levels: Mapping[str, int | None] | None = None) -> list[PlannedTrial]:
        """One participant's trials of this block: main slots in the row's order, each slot
        one trial per screen of its set (`levels`: levels per set name); after every `every`-th
        main trial of the study (counted over the blocks, `done_before` in earlier ones) the
        catch trials due there, in the file's order."""
        out: list[PlannedTrial] = []
        done = done_before
        for slot in row:
            name = self.block.trials[slot]
            for videos in self.screens((levels or {}).get(name)):
                out.append(PlannedTrial(self.block.name, "main", name, slot, videos=videos))
                done += 1
                for c in catch:
                    if done % c.every == 0:
                        out.append(PlannedTrial(self.block.name, "catch", c.source, None,
                                                c.kind))
        return out


@dataclass(frozen=True)
class SetInfo:
    levels: int | None
    duration_s: float | None
    bytes: int | None  # the set's videos on disk, when built
    where: str


@dataclass(frozen=True)
class StudyPlan:
    study: Study
    blocks: list[BlockPlan]
    sets: dict[str, SetInfo]

    def first_sequence(self) -> list[PlannedTrial]:
        out: list[PlannedTrial] = []
        done = 0
        levels = {name: info.levels for name, info in self.sets.items()}
        for plan in self.blocks:
            row = plan.rows[0] if plan.rows else list(range(len(plan.block.trials)))
            trials = plan.sequence(row, self.study.catch, done, levels)
            out += trials
            done += sum(1 for t in trials if t.kind == "main")
        return out

    @property
    def trials_per_participant(self) -> tuple[int, int]:
        """(main trials, catch trials) of one participant."""
        seq = self.first_sequence()
        main = sum(1 for t in seq if t.kind == "main")
        return main, len(seq) - main

    def expected_s(self) -> float | None:
        """Seconds one participant takes (see ANSWER_S): None when a set's size is unknown."""
        total = OVERHEAD_S + BREAK_S * sum(1 for b in self.blocks if b.block.break_after)
        for trial in self.first_sequence():
            info = self.sets.get(trial.set_name or "") if trial.set_name else None
            if trial.kind == "catch" and trial.catch_kind == "instructed":
                # An instructed catch shows a set of the block: the first main trial's.
                block = next(b for b in self.blocks if b.block.name == trial.block)
                info = self.sets.get(block.block.trials[0])
            if info is None or info.levels is None or info.duration_s is None:
                return None
            # Videos shown together play together: a screen lasts one video.
            watched = info.levels if trial.videos is None else 1
            total += watched * info.duration_s + ANSWER_S
        return total

    def download_bytes(self) -> int | None:
        """What one participant downloads: every distinct set's videos once (None if unknown)."""
        names = {t.set_name for t in self.first_sequence() if t.set_name}
        sizes = [self.sets[n].bytes for n in sorted(names)]
        return None if any(s is None for s in sizes) else sum(s for s in sizes if s is not None)


def set_info(study: Study, media_dir: Path) -> dict[str, SetInfo]:
    """Per named set: its levels and duration (from the request, or the built set's manifest)
    and its videos' bytes where the set is in `media_dir`."""
    out: dict[str, SetInfo] = {}
    for s in study.sets:
        if s.set_id is not None:
            manifest = media_dir / s.set_id / MANIFEST_NAME
            if not manifest.is_file():
                out[s.name] = SetInfo(None, None, None, f"set {s.set_id} is not in {media_dir}")
                continue
            data = json.loads(manifest.read_text())
            size = sum((media_dir / s.set_id / lv["video"]).stat().st_size
                       for lv in data["levels"] if (media_dir / s.set_id / lv["video"]).is_file())
            out[s.name] = SetInfo(len(data["levels"]), float(data["video"]["duration_s"]), size,
                                  f"set {s.set_id}")
        elif s.request is not None:
            out[s.name] = SetInfo(s.request.levels, float(s.request.duration_s), None,
                                  "built by `stridelab study open`")
    return out


def plan_study(study: Study, media_dir: Path) -> StudyPlan:
    blocks = [BlockPlan(b, [[s] for s in range(len(b.trials))] if b.between
                        else design(b.order, len(b.trials))) for b in study.blocks]
    return StudyPlan(study, blocks, set_info(study, media_dir))


def format_plan(plan: StudyPlan) -> str:
    """The plan as `stridelab study check` prints it."""
    study = plan.study
    main, catch = plan.trials_per_participant
    lines = [f"study {study.slug}: {study.title or '(no title)'}",
             f"trials per participant: {main + catch} ({main} main, {catch} catch)"]
    for b in plan.blocks:
        block = b.block
        lines.append(f"block {block.name}: task {block.task}, order {block.order}, "
                     f"display {block.display_order}{', break after' if block.break_after else ''}")
        if block.task != "pick_one":
            what = {"ab": "pairs", "abc": "triples", "rate": "rating screens"}[block.task]
            each = ", ".join(f"{name} {len(b.screens(plan.sets[name].levels))} {what}"
                             for name in dict.fromkeys(block.trials)
                             if plan.sets.get(name) and plan.sets[name].levels is not None)
            lines.append(f"  {block.task}: {block.schedule if block.task != 'rate' else ''}"
                         f"{'' if block.task == 'rate' else ', '}per named set: "
                         f"{each or 'unknown until the sets are built'}")
        if block.order == "random":
            lines.append("  order table: a seeded random permutation per participant")
        else:
            lines.append(f"  order table ({len(b.rows)} rows; balance holds over multiples of "
                         f"{len(b.rows)} participants):")
            for i, row in enumerate(b.rows):
                lines.append(f"    {i}: " + ", ".join(block.trials[s] for s in row))
    if study.catch:
        lines.append("catch trials: " + "; ".join(
            f"{c.kind}{' of ' + c.source if c.source else ''} after every {c.every} main trials"
            for c in study.catch))
    for name, info in plan.sets.items():
        size = "" if info.bytes is None else f", {info.bytes / 1e6:.1f} MB of video"
        shape = "" if info.levels is None else f"{info.levels} levels x {info.duration_s:g} s, "
        lines.append(f"set {name}: {shape}{info.where}{size}")
    expected = plan.expected_s()
    lines.append("expected time: " + ("unknown until every set is built" if expected is None else
                 f"about {expected / 60:.0f} min (each video watched once, {ANSWER_S:g} s to "
                 f"answer, {OVERHEAD_S / 60:g} min for consent and instructions)"))
    weight = plan.download_bytes()
    lines.append("download per participant: " + ("unknown until every set is built"
                 if weight is None else f"{weight / 1e6:.1f} MB"))
    return "\n".join(lines)
