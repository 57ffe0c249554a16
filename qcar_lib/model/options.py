"""Every point the thesis leaves open, as one named option with a default, its reason and its literal reading.

The rule (written once, here; docs/options.md repeats it): **the default of every
option is the reading the printed text gives, wherever that reading can be
built and simulated; an engineering correction is an alternative, never the
default.** Where the literal reading cannot be built (it is physically
inconsistent, or the design fails), the default is the nearest buildable
reading, and the option says why, with the number that shows it.

Each entry of ``OPTIONS`` is an :class:`Option`: it unpacks as
``(choices, default, reason)`` and records in ``literal`` which choice the
printed text gives (``None`` where the text gives none), and in
``literal_note`` why, or why that reading is not the default. Each option is
a field of :class:`Interpretation`; notebooks expose these names in their
``parameters`` cell so that ``papermill -p <name> <value>`` reruns a chapter
under another reading.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from ._validate import require_choice, require_finite_positive

__all__ = ["LITERAL_RULE", "Option", "Interpretation", "OPTIONS", "option_table", "options_markdown",
           "literal_interpretation", "is_literal", "literal_rule_violations"]

#: the rule every default follows (docs/options.md quotes it).
LITERAL_RULE = ("The default of every option is the reading the printed text gives, wherever that reading "
                "can be built and simulated; an engineering correction is an alternative, never the default. "
                "Where the literal reading cannot be built, the default is the nearest buildable reading and "
                "the option says why, with the number that shows it.")


class Option(tuple):
    """One open point: unpacks as ``(choices, default, reason)``; ``literal`` and ``literal_note`` extra.

    Parameters
    ----------
    choices : tuple of str or None
        Valid values (None: a finite positive number).
    default : str or float
        The value used unless another is given.
    reason : str
        Why this default.
    literal : str or None
        The choice the printed text gives; None where the text is silent (numbers
        nobody can read from the text) or gives no consistent reading.
    literal_note : str
        Where the literal reading is not the default or not a choice: why (and the number).
    buildable : bool
        False when the literal choice exists but cannot be built (the design fails); then the
        default is the nearest buildable reading. Always False when ``literal`` is not a choice.
    """

    def __new__(cls, choices, default, reason, literal=None, literal_note="", buildable=True):
        self = super().__new__(cls, (choices, default, reason))
        self.literal = literal
        self.literal_note = literal_note
        self.buildable = bool(buildable and literal is not None and choices is not None and literal in choices)
        self._buildable_arg = bool(buildable)
        return self

    def __reduce__(self):
        # pickle (Dask, multiprocessing) rebuilds it from all its arguments, not from the tuple alone
        return (type(self), (*self, self.literal, self.literal_note, self._buildable_arg))

    @property
    def choices(self):
        return self[0]

    @property
    def default(self):
        return self[1]

    @property
    def reason(self):
        return self[2]


#: name -> Option(choices or None for a number, default, reason, literal, literal_note). The single source of truth.
OPTIONS: dict[str, Option] = {
    "k_sign": Option(
        ("as_printed", "lqr"),
        "as_printed",
        "Literal: the thesis writes u = Kx in (3.4)/(3.17) for PISMC and u = -Kx in (5.4) for LQR, with one "
        "printed K (Section 5.1.1), so PISMC uses +K and LQR -K (both stable on the vehicle modes). "
        "'lqr' is the correction K_pismc = -K_lqr (both controllers share the LQR closed loop).",
        literal="as_printed",
    ),
    "lqr_design_model": Option(
        ("A_star", "passive4"),
        "A_star",
        "Literal: LQR on (A*, B), A* = A - T H / R (eq. 3.21, with the H and T of Section 5.1.1), Q = 100 I, "
        "R = 0.1, reproduces the printed K closely but not to its printed rounding (two entries differ by more; "
        "the differences are computed in docs/controls.md); the plain 5-state (A, B) has an uncontrollable road "
        "mode and no stabilising Riccati solution. 'passive4' designs on the 4 vehicle states (K5 = 0).",
        literal="A_star",
    ),
    "gain_source": Option(
        ("derived", "printed"),
        "derived",
        "Literal: the procedure of Section 5.1 ('determine the matrix K by using the LQR method') computed; "
        "'printed' types in K = [30.3 0 -2652.6 -99.3 -6530.2] of Section 5.1.1, which the derived K "
        "matches closely but not to its rounding (the differences are computed in docs/controls.md).",
        literal="derived",
    ),
    "lqr_comparison_design": Option(
        ("same_as_pismc", "passive4"),
        "same_as_pismc",
        "Literal: Section 5.1.1 gives one Q, R and one K for both controllers, so the LQR comparison uses "
        "the same gain; 'passive4' gives it an LQR designed on the vehicle states alone.",
        literal="same_as_pismc",
    ),
    "disturbance_estimate": Option(
        ("road_height", "observer", "observer_road_rate", "exact", "none"),
        "road_height",
        "Literal: f = D w_hat with w_hat the estimated road height (the observer's fifth state): Section 2.4 "
        "says the simulation 'will use the estimated road profile as the disturbance', and the input of "
        "(2.19)/(2.24) is printed w(t), without the dot the text keeps elsewhere. 'observer' is the "
        "correction the model's units ask for, f = D w' with the input estimate what of (4.2); "
        "'observer_road_rate' the rate of the road estimate; 'exact' the true w' (Chapter 3's full-state "
        "study); 'none' drops the term.",
        literal="road_height",
    ),
    "plant_road_input": Option(
        ("road_rate",),
        "road_rate",
        "A correction of the print forced by physics: the plant's fifth state is the road height (x5 = w), "
        "so its input must be the road rate w' (x5' = w'). No other choice is buildable.",
        literal=None,
        literal_note="(2.19)/(2.24) print the input as w(t); fed into x5' it would make x5 the time "
                     "integral of the road (0.0125 m s after the 0.1 m, 0.25 s RP1 bump) instead of the "
                     "road height (0 after the bump): physically inconsistent, so not buildable.",
    ),
    "sensors": Option(
        ("acceleration_travel_and_body_displacement", "travel_and_body_displacement",
         "body_displacement", "wheel_displacement", "tyre_and_body_displacement", "full_state"),
        "acceleration_travel_and_body_displacement",
        "Not stated. Two of the candidate sets pass every check the thesis reports of its own sensors "
        "(Section 4.3: rank(CB) = rank B = 1, the rank condition = 6) and observe the road "
        "(qcar_lib.studies.chapter4.sensor_comparison): this default, body acceleration and suspension travel "
        "(the accelerometer and transducer of Section 1.1) plus an absolute body displacement, without "
        "which no sensor sees a constant road offset (03_observer); and 'full_state', C = I, the case "
        "Assumption 1 names. The default is the one that leaves the observer something to estimate, as "
        "Chapter 4 asks of it (to minimise the sensor requirement); the readings grid of 04_simulations "
        "judges every claim under both (docs/verdicts.md).",
        literal=None,
        literal_note="The text gives no consistent reading: acker(A*', C', S) and the scalar 'K = 50' imply "
                     "one output, but one output gives rank [[A, B], [C, 0]] <= 4 + 1 = 5 at lambda = 0 "
                     "(the road row of A and B is zero), against the reported 6 "
                     "(qcar_lib.sim.observer_assumptions.single_output_rank_bound). Nor is 'full_state' the "
                     "literal reading: Assumption 1's 'under full-state measurement (C = I) the above "
                     "assumption is clearly satisfied' names C = I as the case where the assumption holds "
                     "trivially, then checks rank(CB) = 1 'from the system', and Chapter 4 opens with the "
                     "observer as the way to minimise the sensors (with C = I it has nothing to estimate).",
    ),
    "observer_design_model": Option(
        ("A", "A_star"),
        "A",
        "Poles are placed on the plant the observer runs on, so its error dynamics have the chosen poles; "
        "'A_star' is the literal acker(A*', C', S) of Section 5.1.",
        literal="A_star", buildable=False,
        literal_note="Not buildable: the gain placed on A* leaves the estimation error on the plant unstable, "
                     "an eigenvalue of A - L C at about +1e5 1/s (qcar_lib.sim.observer.design_observer refuses it).",
    ),
    "observer_gain_structure": Option(
        ("first_output", "all_outputs"),
        "first_output",
        "'gamma = 1.5 and K = 50' is scalar: with several sensors K_obs weighs the first only; "
        "'all_outputs' puts 50 on every sensor.",
        literal="first_output",
        literal_note="A scalar K on one output is what is printed; with several outputs either choice extends it.",
    ),
    "fig51_road": Option(
        ("rp1", "rp2"),
        "rp1",
        "Figure 5.1 is not described; RP1 (2.26) is the only road the text defines in full.",
        literal=None,
        literal_note="The text does not describe the road of Fig 5.1.",
    ),
    "b_matrix": Option(
        ("corrected", "as_printed"),
        "corrected",
        "Eq. (2.22) with Table 2.1 gives B(1) = 1/mb = 0.00345, and the printed K is reproduced with it; "
        "eq. (5.2) prints 0.0345. 'as_printed' simulates with 0.0345.",
        literal="corrected",
        literal_note="The print conflicts with itself: (2.22) and Table 2.1 give 0.00345 (and the printed K "
                     "follows from it), (5.2) prints 0.0345; the default follows the two that agree.",
    ),
    "rp2_second_bump_delay": Option(
        None,
        1.0,
        "RP2's second bump is not timed; 1 s after the first (s) lets the body mode (~1.2 Hz) ring "
        "down partly, so the two bumps interact without overlapping.",
        literal=None, literal_note="Not given; swept for robustness (0.25 to 2 s).",
    ),
    "t_end": Option(None, 5.0, "Simulated span (s) is not given; 5 s covers the RP1 bump at 2.25-2.5 s and "
                              "2.5 s of settling, and the RP2 second bump.",
                    literal=None, literal_note="Not given; swept for robustness (3 to 10 s)."),
    "dt": Option(None, 1e-3, "Fixed step (s) of the exponential integrator (qcar_lib.sim.simulate); puts the "
                             "bump edges on grid points; the run on the grid is within 1e-6 of a DOP853 reference on the same "
                             "grid (tests/test_simulate.py), while a peak read on the grid differs from a finer "
                             "grid's by more (the largest difference is computed in docs/controls.md).",
                 literal=None, literal_note="A numerical choice, not a reading."),
    "observer_pole_scale": Option(
        None,
        4.0,
        "Observer poles S are not given; S = -scale * |fastest LQR closed-loop pole| * [1, 1.1, 1.2, "
        "1.3, 1.4], 4x within the usual 2-6x rule: faster than the loop it serves, and the RP1 road "
        "estimate stays within 1 mm (target 5 % of the bump, 03_observer).",
        literal=None, literal_note="Not given; swept for robustness (2 to 10).",
    ),
}


@dataclass(frozen=True)
class Interpretation:
    """One reading of the thesis: a value for every open point. Defaults follow :data:`LITERAL_RULE`.

    Each field is documented in :data:`OPTIONS` (choices, default, reason).
    The numeric fields carry units: ``rp2_second_bump_delay``, ``t_end`` and ``dt`` in s,
    ``observer_pole_scale`` dimensionless.

    Raises
    ------
    ValueError
        A choice that is not one of the option's, or a number that is not finite and positive.

    Examples
    --------
    >>> interp = Interpretation()
    >>> interp.k_sign, interp.t_end, interp.dt           # the literal reading; s, s
    ('as_printed', 5.0, 0.001)
    >>> Interpretation(k_sign="lqr").k_sign
    'lqr'
    >>> Interpretation(k_sign="upside_down")
    Traceback (most recent call last):
    ...
    ValueError: k_sign must be one of ['as_printed', 'lqr']; got 'upside_down'
    """

    k_sign: str = OPTIONS["k_sign"][1]
    lqr_design_model: str = OPTIONS["lqr_design_model"][1]
    gain_source: str = OPTIONS["gain_source"][1]
    lqr_comparison_design: str = OPTIONS["lqr_comparison_design"][1]
    disturbance_estimate: str = OPTIONS["disturbance_estimate"][1]
    plant_road_input: str = OPTIONS["plant_road_input"][1]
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


def is_literal(name: str, value) -> bool:
    """Whether ``value`` of option ``name`` is the reading the printed text gives."""
    return OPTIONS[name].literal is not None and value == OPTIONS[name].literal


def literal_interpretation(**changes) -> Interpretation:
    """The interpretation whose every option with a buildable literal choice takes it (plus ``changes``).

    Options whose literal reading is not a choice (not buildable, or none in the text) keep their default.

    Parameters
    ----------
    **changes
        Fields of :class:`Interpretation` to set otherwise.

    Returns
    -------
    Interpretation

    Examples
    --------
    Under :data:`LITERAL_RULE` the literal reading is the default one:

    >>> literal_interpretation() == Interpretation()
    True
    >>> literal_interpretation(t_end=0.5).t_end             # s
    0.5
    """
    lit = {k: o.literal for k, o in OPTIONS.items() if o.buildable}
    return Interpretation(**{**lit, **changes})


def literal_rule_violations(options: dict | None = None) -> list[str]:
    """Options whose default is not their buildable literal reading (empty when the rule holds).

    An option breaks :data:`LITERAL_RULE` when its literal choice is buildable and
    is not the default, or when the literal reading is set aside (not buildable,
    or none) without a ``literal_note`` saying why.
    """
    bad = []
    for k, o in (OPTIONS if options is None else options).items():
        if o.buildable and o.default != o.literal:
            bad.append(f"{k}: default {o.default!r} but the literal reading {o.literal!r} can be built")
        elif not o.buildable and o.literal is not None and not o.literal_note:
            bad.append(f"{k}: literal reading {o.literal!r} set aside without a reason")
    return bad


def _literal_cell(o: Option) -> str:
    if o.literal is None:
        cell = "none"
    elif o.buildable:
        cell = f"`{o.literal}`"
    else:
        cell = f"`{o.literal}` (not buildable)"
    return cell + (f": {o.literal_note}" if o.literal_note else "")


def option_table() -> list[dict]:
    """Rows ``{name, choices, default, literal, reason}`` for docs/options.md and the notebooks."""
    return [
        {"name": k, "choices": "number" if o.choices is None else ", ".join(o.choices), "default": o.default,
         "literal": _literal_cell(o), "reason": o.reason}
        for k, o in OPTIONS.items()
    ]


def options_markdown() -> str:
    """The interpretation options as a markdown table (docs/options.md embeds it)."""
    lines = ["| option | choices | default | literal (the printed text) | why this default |", "|---|---|---|---|---|"]
    for r in option_table():
        cells = [f"`{r['name']}`", r["choices"], f"`{r['default']}`", r["literal"], r["reason"]]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)
