"""The explorer (issue 27): its numbers are the library's, every control moves them, latest wins,
and a setting that cannot be built shows its reason and keeps the last figures.

The library's side is built here without ``qcar_lib.studies.explorer``: ``make_design`` with the
setting's arguments, ``run_scenarios``, ``claim_inputs`` and ``judge_all``, as 04_simulations does.
"""

import warnings

import numpy as np
import pytest

from qcar_lib.studies import explorer as ex
from qcar_lib.studies import explorer_app as exapp
from qcar_lib.studies.chapter5.runs import claim_inputs, run_scenarios
from qcar_lib.studies.claims import judge_all
from qcar_lib.sim.design import make_design, thesis_roads
from qcar_lib.model.quarter_car import CRITERIA, QuarterCarParams
from qcar_lib.model.options import Interpretation

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

#: control -> (context it needs to matter, a changed value)
CHANGES = {
    "rho": ({}, 1e5), "delta": ({}, 40.0), "C_scale": ({}, 2.0),
    "C1": ({}, 300.0), "C2": ({}, 700.0), "C3": ({}, 9000.0), "C4": ({}, 6000.0), "C5": ({}, 7000.0),
    "q_weight": ({}, 1000.0), "r_weight": ({}, 0.01),
    "observer_pole_scale": ({}, 2.0), "gamma": ({}, 3.0), "K_obs": ({}, 20.0), "sensors": ({}, "full_state"),
    "mb": ({}, 350.0), "mw": ({}, 45.0), "kb": ({}, 20000.0), "kw": ({}, 150000.0), "cb": ({}, 1500.0),
    "road": ({}, "iso8608"), "bump_height": ({}, 0.05), "bump_length": ({}, 0.4),
    "pothole_depth": ({"road": "bump_then_pothole"}, 0.1), "iso_class": ({"road": "iso8608"}, "E"),
    "rp2_second_bump_delay": ({}, 0.5), "t_end": ({}, 6.0), "dt": ({}, 5e-4),
    "k_sign": ({}, "lqr"), "lqr_design_model": ({}, "passive4"), "gain_source": ({}, "printed"),
    "lqr_comparison_design": ({}, "passive4"), "disturbance_estimate": ({}, "observer"),
    "observer_gain_structure": ({}, "all_outputs"), "fig51_road": ({}, "rp2"), "b_matrix": ({}, "as_printed"),
}


def library_view(setting):
    """The library's own numbers for ``setting`` (no qcar_lib.studies.explorer in this path)."""
    s = {**ex.THESIS, **setting}
    interp = Interpretation(**{n: s[n] for n in ex.READINGS}, sensors=s["sensors"],
                            observer_pole_scale=s["observer_pole_scale"], t_end=s["t_end"], dt=s["dt"],
                            rp2_second_bump_delay=s["rp2_second_bump_delay"])
    design = make_design(QuarterCarParams(**{k: s[k] for k in ("mb", "mw", "kb", "kw", "cb")}), interp,
                         C=s["C_scale"] * np.array([[s[f"C{i}"] for i in range(1, 6)]]), rho=s["rho"],
                         delta=s["delta"], q_weight=s["q_weight"], r_weight=s["r_weight"], gamma=s["gamma"],
                         K_obs=s["K_obs"])
    roads = thesis_roads(interp, s["bump_height"], 2.25, 2.25 + s["bump_length"])
    if s["road"] == "bump_then_pothole":
        from qcar_lib.model.road import Bump, BumpRoad, pothole
        roads["fig5_1"] = BumpRoad([Bump(s["bump_height"], 2.25, 2.25 + s["bump_length"]),
                                    pothole(s["pothole_depth"], 3.25, 3.25 + s["bump_length"])])
    elif s["road"] == "iso8608":
        from qcar_lib.model.iso8608 import iso_road
        roads["fig5_1"] = iso_road(s["iso_class"], ex.ISO_SPEED, np.random.default_rng(ex.ISO_SEED), n_components=200)
    sims = run_scenarios(design, roads, include_rho=False)
    inputs = claim_inputs(design, sims, s["bump_height"], roads)
    return {"design": design, "sims": sims, "inputs": inputs, "verdicts": judge_all(inputs, with_margins=False)}


def fingerprint(lib):
    """What the library computed: every metric of every scenario, sigma, the estimates, the gains."""
    m = lib["inputs"]
    vals = [v[stat] for sc in m["metrics"].values() for c in sc.values() for v in c.values() for stat in ("peak", "rms")]
    vals += [m["sigma"]["max_abs"], *[e for d in m["estimates"].values() for e in d.values()], *m["road"].values()]
    d = lib["design"]
    vals += [*d.K_pismc.ravel(), *d.K_lqr.ravel(), *np.ravel(d.observer.L)]
    return np.array(vals, float)


@pytest.fixture(scope="module")
def base():
    return {ctx_key: library_view(dict(ctx)) for ctx_key, ctx in
            {"": {}, "road=bump_then_pothole": {"road": "bump_then_pothole"},
             "road=iso8608": {"road": "iso8608"}}.items()}


def test_every_control_of_the_app_has_a_change_here():
    assert set(CHANGES) == set(ex.THESIS)
    assert set(ex.THESIS) == set(exapp._control_specs())


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_control_changes_what_the_library_computes_and_the_explorer_shows_it(name, base):
    ctx, value = CHANGES[name]
    assert ex.THESIS[name] != value
    key = ",".join(f"{k}={v}" for k, v in ctx.items())
    setting = {**ctx, name: value}
    lib, view = library_view(setting), ex.compute(setting)
    # the library's numbers move with the control ...
    before, after = fingerprint(base[key]), fingerprint(lib)
    assert before.shape != after.shape or not np.allclose(before, after, rtol=1e-9, atol=0), name
    # ... and the explorer shows exactly the library's numbers
    assert fingerprint(lib).tolist() == fingerprint({"design": view["design"], "inputs": view["inputs"]}).tolist()
    assert {c: view["verdicts"][c]["verdict"] for c in ex.CLAIMS_SHOWN} == \
        {c: lib["verdicts"][c]["verdict"] for c in ex.CLAIMS_SHOWN}
    for row in view["table"]:
        assert row["peak"] == lib["sims"]["fig5_1"][row["controller"]].metrics[row["criterion"]]["peak"]
        assert row["rms"] == lib["sims"]["fig5_1"][row["controller"]].metrics[row["criterion"]]["rms"]


def test_the_fingerprint_sees_a_changed_run():
    # built to break it: the same setting twice must not count as a change, a changed one must
    a, b = fingerprint(library_view({})), fingerprint(library_view({}))
    assert np.allclose(a, b)
    assert not np.allclose(a, fingerprint(library_view({"rho": 30.0})))


def test_start_state_is_the_literal_reading_and_the_notebook_start_maps_to_it():
    from qcar_lib.pipeline import notebook_params as params

    values = params.defaults("E1_explorer")
    assert ex.start_from_parameters(values) == {k: ex.THESIS[k] for k in ex.start_from_parameters(values)}
    assert set(ex.start_from_parameters(values)) == set(ex.THESIS)
    with pytest.raises(ValueError, match="C must hold 5"):
        ex.start_from_parameters({**values, "C": [1.0, 2.0]})


def test_bad_setting_names_the_parameter():
    with pytest.raises(ValueError, match="unknown names"):
        ex.compute({"rhoo": 3.0})
    with pytest.raises(ValueError, match="road must be one of"):
        ex.compute({"road": "cobbles"})


# ------------------------------------------------------------------------ the app

class Manual:
    """A scheduler that runs callbacks only when told (a kernel between two messages)."""

    def __init__(self):
        self.queue = []

    def __call__(self, cb):
        self.queue.append(cb)

    def run(self):
        while self.queue:
            self.queue.pop(0)()


def test_latest_wins_renders_only_the_last_of_a_burst():
    rendered, sched = [], Manual()
    lw = ex.LatestWins(rendered.append, sched)
    for rho in (1.0, 10.0, 100.0, 1e5):
        lw.submit({"rho": rho})
    sched.run()
    assert rendered == [{"rho": 1e5}]
    sched.run()  # nothing newer: no second render
    assert rendered == [{"rho": 1e5}]
    lw.submit({"rho": 2.0})
    sched.run()
    assert rendered[-1] == {"rho": 2.0} and len(rendered) == 2


def test_a_scheduler_that_does_not_coalesce_would_be_caught():
    # built to break it: with an immediate scheduler every event renders, and the count shows it
    rendered = []
    lw = ex.LatestWins(rendered.append, lambda cb: cb())
    for rho in (1.0, 10.0, 100.0):
        lw.submit({"rho": rho})
    assert len(rendered) == 3


def test_app_burst_of_slider_events_renders_once_with_the_latest():
    sched = Manual()
    app = exapp.Explorer(schedule=sched)
    assert app.renders == 1
    for rho in (10.0, 100.0, 1000.0, 1e5):
        app.controls["rho"].value = rho  # as the widget's comm messages would, one by one
    app.controls["k_sign"].value = "lqr"
    sched.run()
    assert app.renders == 2
    lib = library_view({"rho": 1e5, "k_sign": "lqr"})
    assert app.view["verdicts"]["C2"]["verdict"] == lib["verdicts"]["C2"]["verdict"]
    peak = lib["sims"]["fig5_1"]["pismc"].metrics["body_acceleration"]["peak"]
    assert f"data-value='{peak!r}'" in app.table.value
    assert f"data-verdict='{lib['verdicts']['C4']['verdict']}'" in app.verdicts.value
    assert set(app.timings) >= {"design", "simulations", "verdicts", "drawing", "transfer"}


@pytest.mark.parametrize("bad", [{"dt": 1e-7}, {"C2": 200.0 * 59.0 / 290.0}], ids=["budget", "singular_CB"])
def test_unbuildable_setting_shows_its_reason_and_keeps_the_last_figures(bad):
    sched = Manual()
    app = exapp.Explorer(schedule=sched)
    image, table, view = app.image.value, app.table.value, app.view
    app.set(**bad)
    with warnings.catch_warnings():
        sched.run()
    assert app.error and app.error.startswith("This setting cannot be built: ")
    assert "Traceback" not in app.status.value and "cannot be built" in app.status.value
    assert app.image.value == image and app.table.value == table and app.view is view
    app.reset()
    sched.run()
    assert app.error is None and app.setting() == ex.THESIS and "qcar-ok" in app.status.value


def test_reset_restores_the_thesis():
    sched = Manual()
    app = exapp.Explorer(schedule=sched)
    app.set(rho=1e5, mb=400.0, k_sign="lqr")
    sched.run()
    assert app.setting()["mb"] == 400.0
    app.reset_button.click()
    sched.run()
    assert app.setting() == ex.THESIS
    assert app.view["verdicts"]["C2"]["verdict"] == library_view({})["verdicts"]["C2"]["verdict"]


def test_publish_saves_the_start_state_and_nothing_when_live(tmp_path, monkeypatch):
    monkeypatch.setenv("QCAR_OUTPUT_DIR", str(tmp_path / "out"))
    app = exapp.Explorer(schedule=Manual())
    monkeypatch.setenv(ex.LIVE_ENV, "1")
    assert ex.publish(app) is None and not (tmp_path / "out").exists()
    monkeypatch.delenv(ex.LIVE_ENV)
    assert ex.publish(app) is app.figure.fig
    assert (tmp_path / "out" / "figures" / "fig_e1_1_explorer.png").exists()
    import json
    res = json.loads((tmp_path / "out" / "results" / "E1_explorer.json").read_text())
    assert res["verdicts"] == {c: v["verdict"] for c, v in library_view({})["verdicts"].items() if c in ex.CLAIMS_SHOWN}


def test_blas_is_pinned_to_the_threads_asked():
    assert ex.limit_blas_threads(1) == 1
    assert ex.limit_blas_threads(2) == 2  # the setter really sets (not a constant 1)
    ex.limit_blas_threads(1)


def test_site_page_of_the_explorer_needs_no_widget_javascript():
    import nbformat

    from qcar_lib.pipeline.website import WIDGET_MIME, without_widgets

    nb = nbformat.v4.new_notebook()
    nb.metadata["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    cell = nbformat.v4.new_code_cell("app.widget")
    cell.outputs = [nbformat.v4.new_output("display_data", data={WIDGET_MIME: {"model_id": "x"}, "text/plain": "VBox()"}),
                    nbformat.v4.new_output("display_data", data={"image/png": "iVBORw0KGgo="})]
    nb.cells = [cell]
    out = without_widgets(nb)
    assert "widgets" not in out.metadata
    assert [list(o["data"]) for o in out.cells[0].outputs] == [["text/markdown"], ["image/png"]]
    assert "make explore" in out.cells[0].outputs[0]["data"]["text/markdown"]


# -- drawing (issue 27's latency): decimation for display, blitting, and the note on the entries of C --

def _spike_road_line():
    """A road's height over 5 s at 1 ms with a 2 ms bump: a narrow spike on a 5,001-sample line."""
    from qcar_lib.model.road import Bump, BumpRoad

    t = np.linspace(0.0, 5.0, 5001)
    return t, BumpRoad([Bump(0.02, 2.3005, 2.3025)]).height(t)


def test_minmax_decimation_keeps_the_peak_of_a_narrow_spike_and_a_stride_does_not():
    from qcar_lib.publish.plotting import minmax_decimate

    t, w = _spike_road_line()
    td, wd = minmax_decimate(t, w, 240)
    assert len(td) <= 2 * 240 + 2 and np.all(np.diff(td) > 0)
    assert np.max(np.abs(wd)) == np.max(np.abs(w)) > 0.009  # the displayed peak is the true peak
    assert (wd.min(), wd.max()) == (w.min(), w.max())
    # the broken case: a plain stride of about the same number of samples steps over the spike
    stride = len(t) // len(td) + 1
    assert np.max(np.abs(w[::stride])) < 0.5 * np.max(np.abs(w))
    with pytest.raises(ValueError, match="n_bins must be an integer >= 1"):
        minmax_decimate(t, w, 0)
    with pytest.raises(ValueError, match="t and y must be 1-D arrays of one length"):
        minmax_decimate(t, w[:-1], 10)


def test_displayed_lines_are_decimated_but_their_peaks_and_the_table_are_the_full_runs():
    app = exapp.Explorer(schedule=lambda cb: cb())
    judged = app.view["sims"]["fig5_1"]
    for k in CRITERIA:
        for c in ("passive", "lqr", "pismc"):
            line = app.figure.lines[(k, c)]
            assert len(line.get_xdata()) < len(judged[c].t) // 4  # thinned for display
            assert np.max(np.abs(line.get_ydata())) == judged[c].metrics[k]["peak"]  # its peak kept
    row = next(r for r in app.view["table"] if (r["controller"], r["criterion"]) == ("pismc", "body_acceleration"))
    assert row["peak"] == judged["pismc"].metrics["body_acceleration"]["peak"]
    assert len(judged["pismc"].t) == 5001  # the numbers come from the full-resolution run


def _pixels(fig):
    return np.asarray(fig.fig.canvas.buffer_rgba())[..., :3].astype(int)


def _differing_fraction(a, b, level=32):
    """Fraction of pixels of two canvases differing by more than ``level`` (of 255) in a channel."""
    return float((np.abs(_pixels(a) - _pixels(b)).max(axis=2) > level).mean())


def _drawn(fig, *views):
    """``fig`` after drawing each of ``views`` in turn (the first draw freezes the layout)."""
    for v in views:
        fig.update(v)
        fig.draw()
    return fig


@pytest.fixture(scope="module")
def two_views():
    return ex.compute({}), ex.compute({"rho": 1e5, "bump_height": 0.05})


def test_blitted_figure_after_a_move_equals_a_fresh_full_draw(two_views):
    v0, v1 = two_views
    blitted = _drawn(exapp._Figure(), v0, v1)
    assert blitted.backgrounds_redrawn >= 1  # the move changed some panel's limits
    full = _drawn(exapp._Figure(blit=False), v0, v1)  # the same frozen layout, every draw a full canvas.draw()
    assert _differing_fraction(blitted, full) < 1e-4  # antialiasing at a few edge pixels only
    # a move that keeps every panel's limits redraws no background, and still equals a full draw
    assert _drawn(blitted, v1).backgrounds_redrawn == 0 and _differing_fraction(blitted, full) < 1e-4
    # back to the first state: the kept backgrounds are found, and the pixels equal a full draw of it
    _drawn(blitted, v0)
    _drawn(full, v0)
    assert blitted.backgrounds_redrawn == 0 and _differing_fraction(blitted, full) < 1e-4


def test_a_blit_that_keeps_stale_backgrounds_is_caught(two_views):
    # the broken case: the panels' limits changed but their old backgrounds (ticks) are reused
    v0, v1 = two_views
    stale = _drawn(exapp._Figure(), v0)
    stale._lookup = lambda i, limits: next(iter(stale._backgrounds[i].values()))  # any background it holds
    stale = _drawn(stale, v1)
    full = _drawn(exapp._Figure(blit=False), v0, v1)
    assert _differing_fraction(stale, full) > 1e-3


def test_explorer_names_the_inert_entries_of_c_from_the_library():
    from qcar_lib.studies import chapter3

    view = ex.compute({})
    lib = chapter3.design_dependence(view["design"], observed=True)
    assert view["c_entries"]["observed"]["observer_only"] == [f"C{j + 1}" for j in lib["observer_only"]] == ["C3", "C4"]
    assert view["c_entries"]["full_state"]["inert"] == ["C3", "C4"]
    assert view["c_entries"]["observed"]["live"] == ["C1", "C2", "C5"]
    app = exapp.Explorer(schedule=lambda cb: cb())
    assert "C3, C4: act only through the observer&#x27;s correction" in app.c_note.value
    assert "Live: C1, C2, C5." in app.c_note.value
    assert app.c_note in app.widget.children[0].children[0].children[0].children  # beside the C controls


def test_a_b_with_a_row_on_xb_makes_c3_live_in_the_explorers_note():
    import dataclasses

    design, _ = ex.design_of({})
    B = design.B.copy()
    B[2, 0] = 1e-4  # the case built to break a fixed list [C3, C4]: C3 now enters through CB
    broken = dataclasses.replace(design, plant=dataclasses.replace(design.plant, B=B))
    e = ex.c_entries(broken)
    assert "C3" in e["observed"]["live"] and "C3" in e["full_state"]["live"] and e["full_state"]["inert"] == ["C4"]
    note = ex.c_entries_note(e)
    assert note.startswith("C4: acts only through the observer's correction") and "C3" in note.split("Live:")[1]
