"""The shared vocabulary: the names every package agrees on (DESIGN.md's glossary) and the paper's
constants. One definition each; validators, CLIs and pages read these tuples."""

from __future__ import annotations

from typing import Final

RUNNERS: Final[tuple[str, ...]] = ("male", "female")
"""The simulated runners: a body plus its controller (`simulation/params/<runner>.toml`)."""

BODIES: Final[tuple[str, ...]] = (*RUNNERS, "clip")
"""What a clip can be drawn on: a runner's body, or the clip's own bone lengths."""

SYNTHETIC_NOISE_TYPES: Final[tuple[str, ...]] = (
    "white", "sinusoidal", "in_phase_sine", "in_phase_triangle")
"""The noise types made from random draws alone (the paper's three and in-phase triangle)."""
NOISE_TYPES: Final[tuple[str, ...]] = (*SYNTHETIC_NOISE_TYPES, "data_driven")
"""Every noise type; `data_driven` samples deviations from a model of real runners' cycle-to-cycle
variability (`simulation.noise.data_driven`)."""
IN_PHASE_TYPES: Final[tuple[str, ...]] = ("in_phase_sine", "in_phase_triangle")
"""Noise types whose knots sit at each DOF's own extrema every cycle (the paper's choice)."""

INJECTIONS: Final[tuple[str, ...]] = ("kinematic", "sensor", "torque")
RUNNER_INJECTIONS: Final[tuple[str, ...]] = ("sensor", "torque")
"""How noise reaches a simulated runner: its servos' sensed angle (Eq. 5) or their torque (Eq. 4).
A clip has no servos: its noise is `kinematic`, added to the joint angles."""

VIEWS: Final[tuple[str, ...]] = ("side", "three_quarter", "front", "fixed")
"""The cameras a set can be rendered from (`--view`; the default is in render.toml): three that
follow the runner (from the side, three-quarter front, the front) and `fixed`, one camera that
does not move and sees the whole run."""

STYLES: Final[tuple[str, ...]] = ("capsule", "mannequin", "stick", "point_light")
"""How the body is drawn (`--style`): the body's own geoms, a smoother human figure of visual-only
geoms, lines between the joint centres with a head, or white dots at the joint centres on black
(Johansson's point-light display). Every style draws the same trajectory."""

CONTROLS: Final[tuple[str, ...]] = ("reversed", "mirrored", "inverted")
"""Biological-motion controls applied to every level's frames (`--control`): played backwards,
left-right mirrored, upside down."""

CLIP_LIMIT_RULES: Final[tuple[str, ...]] = ("kinematic", "paper-ratio")
"""How a clip's maximum is found when no value is given (`--limit`)."""

RUNNER_LIMIT_RULES: Final[tuple[str, ...]] = ("auto", "paper-ratio")
"""How a simulated runner's maximum is found: the measured stability limit stepped down for the
set's own seed (`auto`, the default), or the paper's ratio of the reference DOF's own range
(`paper-ratio`, so that a set's levels are spaced as the paper's were)."""

VIDEO_FPS: Final[int] = 30
"""The paper's video rate (frames/s): the sets' default and the rate the scale table and the
in-phase knots are measured at."""
VIDEO_FPS_HZ: Final[float] = float(VIDEO_FPS)

# Bodenheimer, Shleyfman and Hodgins, section 5: the male runner tolerated 0.65 rad peak-to-peak on
# shoulder y, whose unperturbed swing averaged 1.5 rad peak-to-peak; participants preferred about
# 17 % of that swing.
PAPER_LIMIT_RAD: Final[float] = 0.65
PAPER_NOMINAL_RAD: Final[float] = 1.5
PAPER_LIMIT_PCT: Final[float] = 100.0 * PAPER_LIMIT_RAD / PAPER_NOMINAL_RAD
PAPER_PREFERRED_PCT: Final[float] = 17.0

PAPER_TABLE_1: Final[dict[str, dict[str, float]]] = {
    "male": {"shoulder_x": 0.23, "shoulder_y": 1.00, "shoulder_z": 0.07, "elbow_y": 0.11},
    "female": {"shoulder_x": 0.21, "shoulder_y": 1.00, "shoulder_z": 0.09, "elbow_y": 0.09},
}
"""The paper's Table 1: the scale factors of the arm DOF types of its two simulations."""
