"""The narration of every Chapter 5 figure (``chapter5_notes.figure_notes``): a fixed thesis passage with
its section before each figure, a sentence computed from the runs after it, with the verdicts of
the claims it feeds (issue 12, "A notebook reads like the paper").

Every rule is shown to react: altered runs give other sentences, a comparison that turns around
turns the sentence around (and the verdict with it), a ledger of other runs is refused.
"""

from dataclasses import replace

import pytest

from qcar_lib.studies.chapter5 import study as chapter5, notes as chapter5_notes, runs as chapter5_runs
from qcar_lib.studies import claims
from qcar_lib.model.options import literal_interpretation
from qcar_lib.publish.md_tables import quantity

FIGS = list(range(1, 27)) + ["b1"]
COMPARISONS = {4: ("fig5_1", "wheel_deflection"), 5: ("fig5_1", "body_acceleration"),
               6: ("fig5_1", "suspension_travel"), 15: ("RP1", "body_acceleration"),
               16: ("RP1", "suspension_travel"), 17: ("RP1", "wheel_deflection"),
               18: ("RP2", "body_acceleration"), 19: ("RP2", "wheel_deflection"),
               20: ("RP2", "suspension_travel")}


@pytest.fixture(scope="module")
def literal(chapter5_literal):
    return chapter5_literal  # chapter5.compute(), built once per session (tests/conftest.py)


@pytest.fixture(scope="module")
def notes(literal):
    return chapter5_notes.figure_notes(literal["design"], literal["sims"], literal["claims"])


def _judge(res, sims):
    """The ledger of ``sims`` (same design, roads and chattering runs as ``res``)."""
    inputs = chapter5_runs.claim_inputs(res["design"], sims, res["inputs"]["bump_height"], res["roads"],
                                   res["inputs"]["chattering"])
    return claims.judge_all(inputs)


def _swapped(sims):
    """The runs with PISMC and LQR exchanged on the three roads (a case where PISMC is the worse)."""
    out = dict(sims)
    for sc in ("fig5_1", "RP1", "RP2"):
        out[sc] = {**sims[sc], "pismc": sims[sc]["lqr"], "lqr": sims[sc]["pismc"]}
    return out


def _relation_agrees(note: str, p: dict, q: dict) -> bool:
    """The note's 'PISMC ... LQR's' clause says what the metrics say (checked independently of the code)."""
    if p["peak"] < q["peak"] and p["rms"] < q["rms"]:
        return "PISMC's peak and RMS are both below LQR's" in note
    if p["peak"] > q["peak"] and p["rms"] > q["rms"]:
        return "PISMC's peak and RMS are both above LQR's" in note
    return "both below LQR's" not in note and "both above LQR's" not in note


def test_every_figure_has_a_thesis_passage_and_a_computed_run_passage(notes):
    assert list(notes) == FIGS
    for n, v in notes.items():
        assert set(v) == {"thesis", "run"}
        assert v["thesis"].startswith("> **The thesis (Section 5.1." if n != "b1" else "> **Beyond the thesis.**")
        assert "Section 5." in v["thesis"]
        assert v["run"].startswith("**This run.**") and any(ch.isdigit() for ch in v["run"])
        assert any(f"**{verdict}**" in v["run"] for verdict in claims.VERDICTS), n
        for cid in chapter5_notes.FIGURE_CLAIMS[n]:
            assert cid in v["run"], (n, cid)


def test_thesis_passages_are_fixed_text_and_name_their_figure(literal, notes):
    for n in range(1, 27):
        sec, statement = chapter5_notes.THESIS_STATEMENTS[n]
        assert notes[n]["thesis"].startswith(f"> **The thesis (Section {sec}, Fig 5.{n}).**")
    # the thesis passage does not depend on the run
    sims = _swapped(literal["sims"])
    other = chapter5_notes.figure_notes(literal["design"], sims, _judge(literal, sims))
    assert all(other[n]["thesis"] == notes[n]["thesis"] for n in FIGS)


def test_run_passages_quote_the_runs_numbers(literal, notes):
    s = literal["sims"]
    m = s["fig5_1"]["pismc"].metrics["body_acceleration"]
    assert f"PISMC: peak {quantity('body_acceleration', m['peak'])}" in notes[5]["run"]
    assert f"RMS {quantity('body_acceleration', m['rms'])}" in notes[5]["run"]
    for n, (sc, crit) in COMPARISONS.items():
        p, q = s[sc]["pismc"].metrics[crit], s[sc]["lqr"].metrics[crit]
        assert _relation_agrees(notes[n]["run"], p, q), n
    for cid in ("C1", "C10"):
        assert f"{cid} (" in notes[4]["run"] and f"**{literal['claims'][cid]['verdict']}**" in notes[4]["run"]
    assert "`rp2_second_bump_delay`" in notes[18]["thesis"]  # Greek letters only for whole words


def test_notes_change_when_the_numbers_change(literal, notes):
    s = literal["sims"]
    r = s["fig5_1"]["pismc"]
    met = {k: dict(v) for k, v in r.metrics.items()}
    met["body_acceleration"]["peak"] *= 2.0
    altered = {**s, "fig5_1": {**s["fig5_1"], "pismc": replace(r, metrics=met)}}
    other = chapter5_notes.figure_notes(literal["design"], altered, _judge(literal, altered))
    assert other[5]["run"] != notes[5]["run"]
    assert quantity("body_acceleration", met["body_acceleration"]["peak"]) in other[5]["run"]
    c10 = literal["claims"]["C10"]
    head = f"C10 ({c10['claim']}; {c10['where']}): "
    assert other[4]["run"] == notes[4]["run"].replace(  # the wheel-deflection figure's numbers are untouched
        head + f"**{c10['verdict']}**", head + f"**{_judge(literal, altered)['C10']['verdict']}**")


def test_a_comparison_that_turns_around_turns_the_sentence_and_the_verdict(literal, notes):
    """The rule that can fail: 'PISMC below LQR' is said only when the metrics say so."""
    assert "PISMC's peak and RMS are both below LQR's" in notes[5]["run"]  # the literal reading
    sims = _swapped(literal["sims"])
    ledger = _judge(literal, sims)
    other = chapter5_notes.figure_notes(literal["design"], sims, ledger)
    for n, (sc, crit) in COMPARISONS.items():
        p, q = sims[sc]["pismc"].metrics[crit], sims[sc]["lqr"].metrics[crit]
        assert _relation_agrees(other[n]["run"], p, q), n
        assert other[n]["run"] != notes[n]["run"]
    assert "PISMC's peak and RMS are both above LQR's" in other[5]["run"]
    assert ledger["C2"]["verdict"] == "not reproduced"
    assert "C2 (" in other[5]["run"] and "**not reproduced**" in other[5]["run"]


def test_another_reading_gives_other_sentences(literal, notes):
    lqr = chapter5.compute(interp=literal_interpretation(k_sign="lqr"), reuse=literal["sims"])
    other = chapter5_notes.figure_notes(lqr["design"], lqr["sims"], lqr["claims"])
    assert other[5]["run"] != notes[5]["run"] and other[8]["run"] != notes[8]["run"]
    # sigma' = CB (u - K x_hat) + ... = -rho phi(sigma) + C (f - f_hat) by (3.4) and (3.17), whatever K's sign,
    # and the estimation error does not depend on the controller: Fig 5.7's sentence is the same
    assert other[7]["run"] == notes[7]["run"]
    for n, (sc, crit) in COMPARISONS.items():
        s = lqr["sims"][sc]
        assert _relation_agrees(other[n]["run"], s["pismc"].metrics[crit], s["lqr"].metrics[crit]), n
        for cid in chapter5_notes.FIGURE_CLAIMS[n]:
            assert f"{cid} ({lqr['claims'][cid]['claim']}; {lqr['claims'][cid]['where']}): " \
                   f"**{lqr['claims'][cid]['verdict']}**" in other[n]["run"]


def test_a_ledger_of_other_runs_is_refused(literal):
    with pytest.raises(ValueError, match="ledger does not belong to these runs: C1"):
        chapter5_notes.figure_notes(literal["design"], _swapped(literal["sims"]), literal["claims"])
    with pytest.raises(ValueError, match="missing"):
        chapter5_notes.figure_notes(literal["design"], literal["sims"], {"C1": literal["claims"]["C1"]})


def test_a_diverged_or_missing_rho_run_is_said_so(literal, notes):
    s = literal["sims"]
    neg = s["rho_negative"]["pismc"]
    assert not neg.truncated and "stay within" in notes[22]["run"]
    cut = {**s, "rho_negative": {"pismc": replace(neg, truncated=True, t_diverged=3.25)}}
    other = chapter5_notes.figure_notes(literal["design"], cut, literal["claims"])
    assert "diverged at t = 3.25 s" in other[22]["run"] and "stay within" not in other[22]["run"]
    assert "diverged at t = 3.25 s" in other[24]["run"]
    no_rho = {k: v for k, v in s.items() if not k.startswith("rho")}
    ledger = _judge(literal, no_rho)
    other = chapter5_notes.figure_notes(literal["design"], no_rho, ledger)
    for n in range(21, 27):
        assert "no ρ =" in other[n]["run"] and "C8 (" in other[n]["run"] and "**not testable**" in other[n]["run"]


def test_same_error_remark_only_when_the_errors_agree():
    assert "does not depend on the controller" in chapter5_notes._same_error_remark(1e-3, 1e-3 * (1 + 1e-9), "Fig 5.2")
    assert chapter5_notes._same_error_remark(1e-3, 1.1e-3, "Fig 5.2") == ""


def test_percent_text_from_hand_made_numbers():
    assert chapter5_notes._pct_text(1.1, 1.0) == "+10 %"
    assert chapter5_notes._pct_text(0.5, 1.0) == "−50 %"
    assert chapter5_notes._pct_text(11.71, 1.0) == "+1071 %"
    assert chapter5_notes._pct_text(1.0, 0.0) == "n/a"


def test_relation_clause_from_hand_made_numbers():
    lo, hi = {"peak": 1.0, "rms": 0.5}, {"peak": 2.0, "rms": 0.7}
    assert chapter5_notes._relation(lo, hi) == "PISMC's peak and RMS are both below LQR's"
    assert chapter5_notes._relation(hi, lo) == "PISMC's peak and RMS are both above LQR's"
    assert chapter5_notes._relation({"peak": 1.0, "rms": 0.9}, hi) == "PISMC's peak is below LQR's and its RMS above LQR's"
