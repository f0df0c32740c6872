"""Simulated observers for the pilot: a participant whose answers follow a stated model, so a
design's power can be measured before paying for a sample.

Observer i's preferred level for a main trial of set s in block b is

    p_i(s, b) = mean + effect(set = s) + effect(block = b) + u_i,   u_i ~ N(0, between_sd^2),

and each trial answers round(p_i(s, b) + e), e ~ N(0, within_sd^2), clipped to 0..N-1 (the
set's levels). Catch trials are answered correctly (the asked video; anything but the catch
clip) unless the observer fails them, with probability `catch_fail` each. Observers answer from
the levels, never from the pixels. All draws come from the Generator the caller passes in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

EFFECT_FACTORS = ("set", "block")
KEYS = ("mean", "between_sd", "within_sd", "effect", "catch_fail")


class ObserverError(ValueError):
    """An observer specification that cannot be used; the message names the key."""


@dataclass(frozen=True)
class ObserverSpec:
    mean: float = 3.0
    between_sd: float = 1.5
    within_sd: float = 2.0
    effects: Mapping[tuple[str, str], float] = field(default_factory=dict)  # (factor, level)
    catch_fail: float = 0.0

    def effect_of(self, set_name: str, block: str) -> float:
        return (self.effects.get(("set", set_name), 0.0)
                + self.effects.get(("block", block), 0.0))

    def text(self) -> str:
        parts = [f"mean={self.mean:g}", f"between_sd={self.between_sd:g}",
                 f"within_sd={self.within_sd:g}"]
        parts += [f"effect={f}:{lv}={v:g}" for (f, lv), v in self.effects.items()]
        if self.catch_fail:
            parts.append(f"catch_fail={self.catch_fail:g}")
        return ",".join(parts)


def parse_number(key: str, raw: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        raise ObserverError(f"{key}: expected a number, got {raw!r}") from None
    if not math.isfinite(value):
        raise ObserverError(f"{key}: expected a finite number, got {raw!r}")
    return value


def parse_numbers(text: str, keys: tuple[str, ...]) -> dict[str, float]:
    """`key=value,key=value` with every key one of `keys`, each at most once, every value a
    finite number (the latent and ladder observers' syntax); ValueError names the bad item."""
    values: dict[str, float] = {}
    for item in [p.strip() for p in text.split(",") if p.strip()]:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"expected key=value, got {item!r}")
        if key not in keys:
            raise ValueError(f"unknown key {key!r}; keys: {', '.join(keys)}")
        if key in values:
            raise ValueError(f"{key}: given twice")
        values[key] = parse_number(key, raw)
    return values


def parse_observer(text: str) -> ObserverSpec:
    """`mean=3,between_sd=1.5,within_sd=2,effect=set:white=1[,effect=block:second=0.5]
    [,catch_fail=0.1]`; keys left out keep their defaults."""
    values: dict[str, float] = {}
    effects: dict[tuple[str, str], float] = {}
    for item in [p.strip() for p in text.split(",") if p.strip()]:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep:
            raise ObserverError(f"observer: expected key=value, got {item!r}")
        if key not in KEYS:
            raise ObserverError(f"observer: unknown key {key!r}; keys: {', '.join(KEYS)}")
        if key == "effect":
            target, sep2, amount = raw.rpartition("=")
            factor, sep3, level = target.partition(":")
            if not (sep2 and sep3 and level):
                raise ObserverError(
                    f"effect: expected FACTOR:LEVEL=AMOUNT (e.g. set:white=1), got {raw!r}")
            if factor not in EFFECT_FACTORS:
                raise ObserverError(f"effect: factor must be one of {', '.join(EFFECT_FACTORS)},"
                                    f" got {factor!r}")
            if (factor, level) in effects:
                raise ObserverError(f"effect: {factor}:{level} given twice")
            effects[(factor, level)] = parse_number("effect", amount)
            continue
        if key in values:
            raise ObserverError(f"{key}: given twice")
        values[key] = parse_number(key, raw)
    for key in ("between_sd", "within_sd"):
        if values.get(key, 0.0) < 0:
            raise ObserverError(f"{key}: must be >= 0, got {values[key]:g}")
    if not 0.0 <= values.get("catch_fail", 0.0) <= 1.0:
        raise ObserverError(f"catch_fail: a share from 0 to 1, got {values['catch_fail']:g}")
    return ObserverSpec(effects=effects, **values)


@dataclass(frozen=True)
class Observer:
    """One simulated participant: the spec and its own intercept u_i."""
    spec: ObserverSpec
    intercept: float

    def level(self, set_name: str, block: str, n_levels: int, rng: np.random.Generator) -> int:
        """A main trial's answer: the preferred level plus trial noise, rounded and clipped."""
        preferred = self.spec.mean + self.spec.effect_of(set_name, block) + self.intercept
        noisy = preferred + rng.normal(0.0, self.spec.within_sd)
        return int(min(max(round(noisy), 0), n_levels - 1))

    def fails_catch(self, rng: np.random.Generator) -> bool:
        return bool(rng.random() < self.spec.catch_fail)


def draw_observer(spec: ObserverSpec, rng: np.random.Generator) -> Observer:
    return Observer(spec, float(rng.normal(0.0, spec.between_sd)))


def answer_position(observer: Observer, *, kind: str, catch_kind: str | None,
                    levels: list[int], is_catch: list[bool], catch_position: int | None,
                    set_name: str, block: str, n_levels: int, rng: np.random.Generator) -> int:
    """The shown position an observer picks, from the levels at each position (and, for a
    catch trial, the position it is about)."""
    if kind == "catch" and catch_kind == "instructed":
        assert catch_position is not None
        if not observer.fails_catch(rng):
            return catch_position
        others = [p for p in range(len(levels)) if p != catch_position]
        return int(others[int(rng.integers(len(others)))]) if others else catch_position
    if kind == "catch" and catch_kind == "generated":
        assert catch_position is not None
        if observer.fails_catch(rng):
            return catch_position
    wanted = observer.level(set_name, block, n_levels, rng)
    for position, (level, catch) in enumerate(zip(levels, is_catch, strict=True)):
        if level == wanted and not catch:
            return position
    raise ObserverError(f"level {wanted} is not among the offered levels {levels}")
