"""A simulated participant through the real HTTP flow, as the participant page drives it:
arrive with Prolific ids, consent, then per trial the state, a batch of view events (every video
played to its end at its native size), the choice; break pages are left with Continue. The
observer answers from the levels at each shown position, which `levels_of` looks up on the
server's database (the pages never reveal them)."""

from __future__ import annotations

import re
import secrets
from collections.abc import Callable
from dataclasses import dataclass

import httpx
import numpy as np

from app.pilot.latent import LatentObserver
from app.pilot.observers import Observer, answer_position
from app.pilot.psychophysics import LadderObserver
from app.pilot.tasks import answer

_CONSENT_VERSION = re.compile(r'name="consent_version" value="(\d+)"')
_BREAK_BLOCK = re.compile(r'name="block" value="([^"]*)"')
MAX_STEPS = 10_000  # a participant's requests; a flow that never ends is a bug, not a pilot


class PilotFlowError(RuntimeError):
    """The server answered the simulated participant in a way a browser could not go on from."""


@dataclass(frozen=True)
class ShownTrial:
    """What the database says a trial is: its kind, set and block, the level and catch flag at
    each position, and the position a catch trial is about."""
    kind: str
    catch_kind: str | None
    set_name: str
    block: str
    levels: list[int]
    is_catch: list[bool]
    catch_position: int | None
    n_levels: int
    design: str = "pick_one"


@dataclass(frozen=True)
class Answer:
    trial_index: int
    position: int
    level: int


def _check(response: httpx.Response, what: str, *ok: int) -> httpx.Response:
    if response.status_code not in ok:
        raise PilotFlowError(f"{what}: HTTP {response.status_code}: {response.text[:300]}")
    return response


def _client_id() -> str:
    return secrets.token_urlsafe(12)


def enrol(client: httpx.Client, slug: str, pid: str) -> str:
    """Arrive from Prolific and consent; the participant's token."""
    ids = {"PROLIFIC_PID": pid, "STUDY_ID": "pilot", "SESSION_ID": f"session-{pid}"}
    page = _check(client.get(f"/e/{slug}", params=ids), "consent page", 200)
    match = _CONSENT_VERSION.search(page.text)
    if match is None:
        raise PilotFlowError(f"consent page for {pid} has no consent form")
    # What the consent page's script measures on a desktop (a study's device gate checks it).
    window = {"window_w": "1920", "window_h": "1080", "touch_only": "0"}
    response = _check(client.post(f"/e/{slug}", data={"consent_version": match.group(1),
                                                        "agree": "yes", **ids, **window},
                                  follow_redirects=False), "consent", 303)
    return response.headers["location"].rsplit("/", 1)[-1]


def run_participant(client: httpx.Client, slug: str, pid: str,
                    observer: Observer | LatentObserver | LadderObserver,
                    rng: np.random.Generator,
                    levels_of: Callable[[str, int], ShownTrial],
                    amplitudes_of: Callable[[str], list[float]] | None = None) -> list[Answer]:
    """One participant from arrival to the end; the answers given, in trial order. A ladder
    observer answers adjust and detect trials (`amplitudes_of(set_name)`: the set's amplitudes
    by level, rad)."""
    token = enrol(client, slug, pid)
    api = f"/api/v1/participants/{token}"
    answers: list[Answer] = []
    for _step in range(MAX_STEPS):
        page = client.get(f"/p/{token}", follow_redirects=False)
        if page.status_code in (302, 303) and page.headers["location"].endswith("/done"):
            return answers
        _check(page, "trial page", 200)
        if 'action="/p/' in page.text and "/continue" in page.text:
            block = _BREAK_BLOCK.search(page.text)
            _check(client.post(f"/p/{token}/continue", data={"block": block.group(1) if block
                                                             else ""}, follow_redirects=False),
                   "break", 303)
            continue
        state = _check(client.get(api), "state", 200).json()
        if state["status"] == "completed":
            return answers
        index = int(state["trial_index"])
        events = [{"id": _client_id(), "type": kind, "position": s["position"],
                   "media_time_s": 0.0 if kind == "play" else float(s["duration_s"] or 0.0),
                   "details": {"displayed_w": s["width"], "native_w": s["width"]}}
                  for s in state["stimuli"] for kind in ("play", "ended")]
        _check(client.post(f"{api}/events", json={
            "events": events, "trial_index": index,
            "client": {"user_agent": "stridelab-pilot", "screen_w": 1920, "screen_h": 1080}}),
            "events", 200)
        shown = levels_of(token, index)
        if isinstance(observer, LadderObserver):
            task = state.get("task") or {}
            if task.get("name") in ("adjust", "detect"):
                answers.append(_ladder_answer(client, task, index, shown, observer, rng,
                                              amplitudes_of))
                continue
            if shown.kind != "catch" or shown.catch_position is None:
                raise PilotFlowError(f"a ladder observer answers adjust and detect trials (and "
                                     f"instructed catch trials), not {shown.design}")
            position = shown.catch_position
        elif isinstance(observer, LatentObserver):
            task = state.get("task") or {}
            given = answer(
                observer, design=shown.design, answer_kind=task.get("answer", "choice"),
                kind=shown.kind, catch_kind=shown.catch_kind,
                catch_position=shown.catch_position, levels=shown.levels,
                is_catch=shown.is_catch, n_levels=shown.n_levels,
                scale_points=int(task.get("scale_points") or 7), rng=rng)
            if given.kind != "choice":
                body = {"id": _client_id(), "kind": given.kind, "positions": given.positions,
                        "trial_index": index}
                if given.values is not None:
                    body["values"] = given.values
                _check(client.post(task["responses_url"], json=body), "response", 201)
                answers.append(Answer(index, given.positions[0],
                                      shown.levels[given.positions[0]]))
                continue
            position = given.positions[0]
        else:
            position = answer_position(
                observer, kind=shown.kind, catch_kind=shown.catch_kind, levels=shown.levels,
                is_catch=shown.is_catch, catch_position=shown.catch_position,
                set_name=shown.set_name, block=shown.block, n_levels=shown.n_levels, rng=rng)
        _check(client.post(f"{api}/choice", json={"id": _client_id(), "position": position,
                                                  "trial_index": index}), "choice", 201)
        answers.append(Answer(index, position, shown.levels[position]))
    raise PilotFlowError(f"participant {pid} did not finish within {MAX_STEPS} steps")


def _ladder_answer(client: httpx.Client, task: dict, index: int, shown: ShownTrial,
                   observer: LadderObserver, rng: np.random.Generator,
                   amplitudes_of: Callable[[str], list[float]] | None) -> Answer:
    """An adjust trial's moves and final level, or a detect trial's pick."""
    url = task["responses_url"]
    if task["name"] == "adjust":
        start = int(task["start_position"])
        path = observer.adjust(start, shown.n_levels, rng)
        for level in path:
            if level != start:
                _check(client.post(url, json={"id": _client_id(), "kind": "move",
                                              "positions": [level], "trial_index": index}),
                       "move", 201)
        final = path[-1]
        _check(client.post(url, json={"id": _client_id(), "kind": "adjust",
                                      "positions": [final], "trial_index": index}),
               "adjust", 201)
        return Answer(index, final, final)
    if amplitudes_of is None:
        raise PilotFlowError("a detect trial needs the set's amplitudes (amplitudes_of)")
    noisy = max(range(len(shown.levels)), key=lambda p: shown.levels[p])
    level = shown.levels[noisy]
    correct = observer.detect(amplitudes_of(shown.set_name)[level], rng)
    position = noisy if correct else 1 - noisy
    _check(client.post(url, json={"id": _client_id(), "kind": "pick", "positions": [position],
                                  "trial_index": index}), "detect", 201)
    return Answer(index, position, shown.levels[position])
