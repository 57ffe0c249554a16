"""Every point the thesis leaves open, as one named option with a default and its reason.

docs/thesis.md's "What the thesis leaves open" lists the gaps; each becomes a field
of :class:`Interpretation`. ``OPTIONS`` documents, for each name, the valid
choices, the default and the one-line reason for it. Notebooks expose these
names in their ``parameters`` cell so that ``papermill -p <name> <value>``
reruns a chapter under another reading.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ._validate import require_choice, require_finite_positive

__all__ = ["Interpretation", "OPTIONS", "option_table", "options_markdown"]

#: name -> (choices or None for a number, default, reason). The single source of truth.
OPTIONS: dict[str, tuple] = {
    "k_sign": (
        ("lqr", "as_printed"),
        "lqr",
        "The thesis uses u = Kx with A+BK stable (3.4, 3.17) but computes K by LQR, whose law is "
        "u = -Kx (5.4); 'lqr' takes K_pismc = -K_lqr so both controllers share the LQR closed loop. "
        "'as_printed' uses +K literally (also stable on the vehicle modes).",
    ),
    "lqr_design_model": (
        ("A_star", "passive4"),
        "A_star",
        "LQR on (A*, B), A* = A - T H / R (eq. 3.21) with Q = 100 I, R = 0.1 reproduces the printed "
        "K to 0.05 %; the plain 5-state (A, B) has an uncontrollable road mode and no stabilising "
        "Riccati solution. 'passive4' designs on the 4 vehicle states (K5 = 0).",
    ),
    "gain_source": (
        ("derived", "printed"),
        "derived",
        "Gains are computed, not typed in; 'printed' uses K = [30.3 0 -2652.6 -99.3 -6530.2] of "
        "Section 5.1.1 to show the rounding does not matter.",
    ),
    "lqr_comparison_design": (
        ("same_as_pismc", "passive4"),
        "same_as_pismc",
        "Section 5.1.1 gives one Q, R and one K for both controllers, so the LQR comparison uses the "
        "same gain; 'passive4' gives it an LQR designed on the vehicle states alone.",
    ),
    "disturbance_estimate": (
        ("observer", "observer_road_rate", "exact", "none"),
        "observer",
        "The control law (3.17) needs f = D w'; the thesis's point is the observer's input estimate "
        "what of (4.2). 'observer_road_rate' uses the rate of the road estimate instead, 'exact' the "
        "true w' (Chapter 3's full-state study), 'none' drops the term.",
    ),
    "sensors": (
        ("acceleration_travel_and_body_displacement", "travel_and_body_displacement",
         "body_displacement", "wheel_displacement", "tyre_and_body_displacement"),
        "acceleration_travel_and_body_displacement",
        "Not stated. The only candidate that matches what the thesis reports of its own check "
        "(rank(CB) = 1, the rank condition = 6) and observes the road: body acceleration and "
        "suspension travel (the accelerometer and transducer of Section 1.1) plus an absolute body "
        "displacement, without which no sensor sees a constant road offset (03_observer).",
    ),
    "observer_design_model": (
        ("A", "A_star"),
        "A",
        "Poles are placed on the plant the observer runs on, so its error dynamics have the chosen "
        "poles; 'A_star' is the literal acker(A*', C', S) of Section 5.1.",
    ),
    "observer_gain_structure": (
        ("first_output", "all_outputs"),
        "first_output",
        "'gamma = 1.5 and K = 50' is scalar: with several sensors K_obs weighs the first only; "
        "'all_outputs' puts 50 on every sensor.",
    ),
    "fig51_road": (
        ("rp1", "rp2"),
        "rp1",
        "Figure 5.1 is not described; RP1 (2.26) is the only road the text defines in full.",
    ),
    "b_matrix": (
        ("corrected", "as_printed"),
        "corrected",
        "Eq. (5.2) prints B(1) = 0.0345 but 1/mb = 0.00345; the printed K is reproduced with the "
        "corrected B, so the typo is in the printing only. 'as_printed' simulates with 0.0345.",
    ),
    "rp2_second_bump_delay": (
        None,
        1.0,
        "RP2's second bump is not timed; 1 s after the first (s) lets the body mode (~1.2 Hz) ring "
        "down partly, so the two bumps interact without overlapping.",
    ),
    "t_end": (None, 5.0, "Simulated span (s) is not given; 5 s covers the RP1 bump at 2.25-2.5 s and "
                        "2.5 s of settling, and the RP2 second bump."),
    "dt": (None, 1e-3, "Fixed step (s) of the exponential integrator (qcar_lib.simulate); puts the "
                       "bump edges on grid points and meets 1e-6 of each criterion's peak."),
    "observer_pole_scale": (
        None,
        4.0,
        "Observer poles S are not given; S = -scale * |fastest LQR closed-loop pole| * [1, 1.1, 1.2, "
        "1.3, 1.4], 4x within the usual 2-6x rule: faster than the loop it serves, and the RP1 road "
        "estimate stays within 1 mm (target 5 % of the bump, 03_observer).",
    ),
}


@dataclass(frozen=True)
class Interpretation:
    """One reading of the thesis: a value for every open point. Defaults are the project's choice.

    Each field is documented in :data:`OPTIONS` (choices, default, reason).
    """

    k_sign: str = OPTIONS["k_sign"][1]
    lqr_design_model: str = OPTIONS["lqr_design_model"][1]
    gain_source: str = OPTIONS["gain_source"][1]
    lqr_comparison_design: str = OPTIONS["lqr_comparison_design"][1]
    disturbance_estimate: str = OPTIONS["disturbance_estimate"][1]
    sensors: str = OPTIONS["sensors"][1]
    observer_design_model: str = OPTIONS["observer_design_model"][1]
    observer_gain_structure: str = OPTIONS["observer_gain_structure"][1]
    fig51_road: str = OPTIONS["fig51_road"][1]
    b_matrix: str = OPTIONS["b_matrix"][1]
    rp2_second_bump_delay: float = OPTIONS["rp2_second_bump_delay"][1]
    t_end: float = OPTIONS["t_end"][1]
    dt: float = OPTIONS["dt"][1]
    observer_pole_scale: float = OPTIONS["observer_pole_scale"][1]

    def __post_init__(self):
        for f in fields(self):
            choices, _, _ = OPTIONS[f.name]
            value = getattr(self, f.name)
            if choices is None:
                object.__setattr__(self, f.name, require_finite_positive(f.name, value))
            else:
                require_choice(f.name, value, choices)

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_mapping(cls, mapping: dict) -> "Interpretation":
        """Build from a dict that may hold other keys too (e.g. a notebook's globals)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in mapping.items() if k in names})


def option_table() -> list[dict]:
    """Rows ``{name, choices, default, reason}`` for the README and the notebooks."""
    return [
        {"name": k, "choices": "number" if c is None else ", ".join(c), "default": d, "reason": r}
        for k, (c, d, r) in OPTIONS.items()
    ]


def options_markdown() -> str:
    """The interpretation options as a markdown table (the README embeds it)."""
    lines = ["| option | choices | default | why this default |", "|---|---|---|---|"]
    for r in option_table():
        lines.append(f"| `{r['name']}` | {r['choices']} | `{r['default']}` | {r['reason']} |")
    return "\n".join(lines)
