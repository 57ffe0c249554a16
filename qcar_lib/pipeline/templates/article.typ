// The replication article ("[Re]", after ReScience C). Prose only: every number, table, verdict and
// caption comes from data.json, which `python -m qcar_lib.pipeline.article` computes from results/*.json.
// Layout code (set/show rules and the table functions) is above the PROSE marker;
// tests/test_article.py checks that no number is typed in below it.
#let d = json("data.json")
#set document(title: d.meta.title, author: d.meta.authors)
#set page(paper: "a4", margin: (x: 2cm, y: 2cm), numbering: "1 / 1",
  header: context { if counter(page).get().first() > 1 [#set text(size: 8pt, fill: gray); #d.meta.title #h(1fr) code #d.meta.results_git] })
#set text(size: 10pt, lang: "en", hyphenate: false)
#set par(justify: true)
#set heading(numbering: "1.")
#show heading: set block(above: 1.2em, below: 0.6em)
#show figure.caption: set text(size: 8.5pt)
#set table(stroke: 0.4pt + gray, inset: 3pt)
#show table: set text(size: 7.5pt)
#show table: set par(justify: false)
#show link: set text(fill: blue.darken(30%))

#let vcolor(v) = if v == "reproduced" { green.lighten(80%) } else if v.starts-with("partly") { orange.lighten(75%) } else if v == "not testable" { gray.lighten(60%) } else { red.lighten(80%) }
#let gcolor(v) = if v == "yes" { green.lighten(80%) } else if v == "partly" { orange.lighten(75%) } else if v == "no" { red.lighten(80%) } else { gray.lighten(60%) }
#let banner() = if d.meta.banner != "" {
  block(fill: red.darken(10%), inset: 8pt, radius: 2pt, width: 100%,
    text(fill: white, weight: "bold", size: 10pt)[#d.meta.banner])
}
#let verdict-table() = table(
  columns: (auto, auto, 3fr, 1.4fr, 1.4fr, 2fr, auto, auto),
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*id*][*verdict*][*claim (thesis)*][*negative control*][*positive control*][*margin of the tolerance*][*robustness*][*readings*],
  ..d.claims.map(c => (
    [#c.id], table.cell(fill: vcolor(c.verdict))[*#c.verdict*], [#c.claim (#c.where)],
    [#c.negative], [#c.positive], [#c.margin], [#c.robustness], [#c.readings_share],
  )).flatten(),
)
#let claims-table() = table(columns: (auto, 1fr, auto), fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*id*][*claim*][*where*],
  ..d.claims.map(c => ([#c.id], [#c.claim], [#c.where])).flatten())
#let rules-table() = table(columns: (auto, 1fr), fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*id*][*rule that decides the claim (measured on the simulations)*],
  ..d.claims.map(c => ([#c.id], [#c.rule])).flatten())
#let metrics-table() = table(
  columns: 8, align: (left, left, right, right, right, right, right, right),
  fill: (x, y) => if y < 2 { gray.lighten(70%) },
  table.header(table.cell(rowspan: 2)[*criterion*], table.cell(rowspan: 2)[*unit*],
    table.cell(colspan: 2)[*passive*], table.cell(colspan: 2)[*LQR*], table.cell(colspan: 2)[*PISMC*],
    [peak], [RMS], [peak], [RMS], [peak], [RMS]),
  ..d.metrics.map(r => ([#r.criterion], [#r.unit], [#r.passive_peak], [#r.passive_rms], [#r.lqr_peak],
    [#r.lqr_rms], [#r.pismc_peak], [#r.pismc_rms])).flatten(),
)
#let grid-table() = table(
  columns: (3fr,) + d.claim_ids.map(_ => auto),
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header([*reading*], ..d.claim_ids.map(i => [*#i*])),
  ..d.grid.map(r => ([#r.reading], ..r.verdicts.map(v => table.cell(fill: gcolor(v))[#v]))).flatten(),
)
#let options-table() = table(
  columns: (auto, auto, auto), align: left,
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*open point (option)*][*default, used here*][*the printed text's reading*],
  ..d.options.map(o => ([#raw(o.name)], [#raw(o.used)], [#o.literal])).flatten(),
)
#let decomposition-table() = table(
  columns: 3, align: (left, right, right),
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*term of the PISMC force (N)*][*peak*][*RMS*],
  [linear term K x̂], [#d.decomposition.linear.peak], [#d.decomposition.linear.rms],
  [disturbance feed-forward], [#d.decomposition.disturbance.peak], [#d.decomposition.disturbance.rms],
  [switching term], [#d.decomposition.switching.peak], [#d.decomposition.switching.rms],
  [total], [#d.decomposition.total.peak], [#d.decomposition.total.rms],
)
#let multiverse-table() = table(
  columns: (auto,) + d.multiverse.rows.map(_ => auto),
  fill: (x, y) => if x == 0 { gray.lighten(70%) },
  [*claim*], ..d.multiverse.rows.map(r => [*#r.id*]),
  [*reproduced, of the built readings*], ..d.multiverse.rows.map(r => [#r.of_built]),
)
#let iso-table() = table(
  columns: 4, align: (left, right, right, right),
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*ISO 8608 class*][*passive*][*LQR*][*PISMC*],
  ..d.a2.iso_rows.map(r => ([#r.class], [#r.passive], [#r.lqr], [#r.pismc])).flatten(),
)
#let fig(key, width: 100%) = {
  let f = d.figures.find(f => f.key == key)
  figure(image(f.file, width: width),
    caption: [#f.thesis: #f.what. Made by notebook #raw(f.notebook)\; file #raw(f.file)#if f.vector [ (vector)].])
}
#let params-table() = table(
  columns: d.model.parameters.len(), align: center,
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  ..d.model.parameters.map(p => [*#raw(p.name)*]), ..d.model.parameters.map(p => [#p.value]),
)
#let timing-table() = table(
  columns: d.timings.rows.len() + 1,
  fill: (x, y) => if x == 0 { gray.lighten(70%) },
  [*notebook*], ..d.timings.rows.map(r => [#raw(r.notebook)]),
  [*wall time*], ..d.timings.rows.map(r => [#r.wall]),
)
#let sources-table() = table(
  columns: (2fr, auto, 3fr),
  fill: (x, y) => if y == 0 { gray.lighten(70%) },
  table.header[*what*][*notebook*][*results key*],
  ..d.sources.map(s => ([#s.what], [#raw(s.notebook)], [#raw(s.key)])).flatten(),
)

// ==== PROSE ====

#align(center)[
  #text(size: 8pt, fill: gray)[A replication in the style of ReScience C]
  #v(0.3em)
  #text(size: 17pt, weight: "bold")[#d.meta.title]
  #v(0.3em)
  #d.meta.authors.join(", ")
]
#v(0.4em)
#banner()
#block(stroke: 0.4pt + gray, inset: 6pt, width: 100%, text(size: 8.5pt)[
  *Original work.* #d.meta.original \
  *Code version* of the verdicts (`04_simulations`): git #raw(d.meta.results_git), qcar_lib sha256 #raw(d.meta.results_sha)…#if d.meta.other_gits != "" [ (other notebooks' results made at git #d.meta.other_gits)]\; article built at git #raw(d.meta.article_git)\; package version #d.meta.version. \
  *Reading shown:* #d.meta.reading#if d.meta.default_reading [ (the default of every option, full run).] else [ — *NOT the default full run* (see the warning above).] \
  *Date:* #d.meta.date.
])

#block(inset: (x: 1em))[
  *Abstract.* We rebuilt, from the printed text alone, the quarter-car active suspension study of Ahmad:
  a proportional-integral sliding mode controller (PISMC) with a Corless–Tu road observer, compared
  with LQR. Each of the thesis's #d.n_claims claims was given a rule that decides it from simulations,
  a negative and a positive control through the same code, and, where the rule has a tolerance, a margin. Under #d.meta.reading,
  #d.counts.reproduced.n of #d.n_claims claims are reproduced (#d.counts.reproduced.ids);
  #d.counts.partly_reproduced.n partly (#d.counts.partly_reproduced.ids);
  #d.counts.not_reproduced.n not reproduced (#d.counts.not_reproduced.ids);
  #d.counts.not_testable.n not testable (#d.counts.not_testable.ids).
  The PISMC's switching term is #d.decomposition.switching_share_of_rms of its force (RMS)#if d.decomposition.switching_small [, below one per cent: what PISMC does differently from LQR comes from the sign of the printed gain and the road feed-forward, not from sliding-mode action] else [: sliding-mode action is a visible part of the force].
  Across #d.multiverse.n_readings sampled readings of the text's open points
  (#d.multiverse.n_built built; #d.multiverse.n_failed cannot be built or are unstable; values unbuildable by
  construction are kept out of the sampled space), #d.multiverse.n_minority of the #d.n_claims claims hold in
  fewer than half of the readings that can be built.
]

= Introduction
The thesis @ahmad2005 models a quarter car (body and wheel masses, suspension spring and damper, tyre spring) with
an actuator between body and wheel, designs a PISMC on the model extended with the road height as a
fifth state, estimates that road with an observer after Corless and Tu @corless1998, and compares the
loop with an LQR of the same weights on a bump road (Chapter 5). Its PISMC follows the sliding-mode
work it cites @sam2004 @sam2003 @sam2002 @yoshimura2001 @yoshimura2002 @edwards1998 @utkin1999. Its claims, each with the section and
figure where it is made, are:

#claims-table()

= Methods
*Model.* The vehicle parameters of Table 2.1 (SI units), the natural frequencies they give (Hz), and
the active model of eqs. 2.19–2.24 with the road rate as the plant's input:
#align(center, params-table())
natural frequencies (body, wheel): #d.model.natural_frequencies_hz Hz.

*Controllers.* The PISMC of eqs. 3.4 and 3.17 (sliding surface σ = C x − ∫ C (A + B K) x dt,
control with a boundary layer) with the printed design values (Section 5.1.1):
C = [#d.thesis_values.C], ρ = #d.thesis_values.rho, δ = #d.thesis_values.delta\; the LQR of eq. 5.4 with the
weights of Section 5.1.1, designed with python-control @pythoncontrol. *Observer.* The Corless–Tu estimator of eqs. 4.1–4.2 with γ = #d.thesis_values.gamma
and gain #d.thesis_values.K_obs.

*Integration.* A fixed-step exponential Runge–Kutta scheme of order three, step #d.dt s over #d.t_end s.
Its accuracy is checked where it matters most, the chattering claim C9: #d.c9.n_steps step sizes from
#d.c9.smallest s to #d.c9.largest s; at or below the resolving bound of #d.c9.bound s, #d.c9.agree give the
verdict of the decided step #d.c9.decided_dt s.

*Open points and the literal rule.* Where the text leaves a choice open, it is an option defined once
(`qcar_lib/model/options.py`), with this rule: _#d.literal_rule _

#align(center, options-table())

*Rules and tolerances.* Each claim is decided by a rule over measured values
(`qcar_lib/studies/claims.py`); where the rule has a tolerance, its margin (in the verdict table of
Section 3) is the tolerance at which the verdict would flip.

#rules-table()
 Every rule is shown failing on a negative control (a
simulation built to break the claim) and passing on a positive one, both through the same code path
as the verdict.

= Results
*Verdicts.* The verdict of every claim under the literal reading, its controls (ok: the control gave
the verdict it was built to give), the margin of its tolerance, its robustness to the numerical
settings (observer pole scale, horizon, second bump's delay), and in how many readings of the grid
it holds:

#verdict-table()

*Performance on the Fig 5.1 road* (the numbers behind C1–C3; literal reading, observer in the loop):

#align(center, metrics-table())

#grid(columns: 2, gutter: 8pt, fig("5.1"), fig("5.5"), fig("5.7"), fig("5.8"))

*Force decomposition.* The PISMC force split into its three terms (Fig 5.b1); the switching term is
bounded by ρ/|CB| = #d.decomposition.switching_bound_N N:

#grid(columns: (1fr, 1.3fr), gutter: 10pt, align(horizon, decomposition-table()), fig("5.b1"))

*The claims over ρ.* #d.rho_sentence

#fig("5.b4", width: 62%)

*Readings grid.* Every claim under each reading of the grid (yes: reproduced, partly, no, n/t: not testable):

#grid-table()

#[#set par(justify: false)
*Multiverse* @steegen2016. #d.multiverse.sentences.join(" ")]

#align(center, multiverse-table())

*A1, tuning* (the future work of Section 6.2). Over a cost of mean RMS body acceleration plus mean
RMS wheel deflection, each relative to the passive car, plus penalties beyond the travel and force
limits, on #d.a1.roads roads, the thesis's PISMC design scores #d.a1.thesis_cost and its LQR
#d.a1.thesis_lqr_cost\; tuning the PISMC's C, ρ, δ and the observer's γ with the thesis's K lowers its cost
to #d.a1.tuned_cost (#d.a1.gain_pct lower), with the tuned LQR's K to #d.a1.tuned_cost_with_tuned_K, while
the LQR with tuned weights reaches #d.a1.lqr_tuned_cost.

*A2, robustness.* On ISO 8608 random roads @iso8608 the ISO 2631-1 weighted RMS body acceleration
@iso2631 (m/s²) is
#align(center, iso-table())
and over #d.a2.mc_samples Monte Carlo samples of the vehicle parameters the median RMS body acceleration is
#d.a2.mc_p50_rms_acc.passive (passive), #d.a2.mc_p50_rms_acc.lqr (LQR) and #d.a2.mc_p50_rms_acc.pismc (PISMC) m/s².

= Discussion
#[#set par(justify: false)
*What holds and why.* #d.summary]

The claims that hold (#d.counts.reproduced.ids) hold for a reason the force decomposition shows:
the linear term carries the force (its RMS is #d.decomposition.linear_over_total_rms times the total's),
the switching term is #d.decomposition.switching_share_of_rms of it (RMS)#if d.decomposition.switching_small [, so PISMC and LQR differ by what
their linear laws and the road feed-forward do] else [, so part of the difference is sliding-mode action]. The negative controls of the performance claims test
exactly that, through the same simulations as the verdicts:
#for c in d.performance_controls [ #c.ids, with #c.case: #c.verdict. ]

*What does not hold.* #for f in d.fails [ #f.id (#f.verdict): #f.note. ]

= Reproducibility
Two commands rebuild everything from a fresh clone: `make figures` (runs the notebooks, writes
`figures/` and `results/`) then `make article` (this document, into `build/article/`). The environment
is pinned in `environment/requirements.txt` (pip) and `environment/environment.yml` (conda); the PDF
is set by typst, which the `typst` package of PyPI ships (no TeX installation). Wall times of the
notebooks in the run shown (from `build/manifest/`), #d.timings.total in all:

#align(center, timing-table())

Where each part comes from:

#sources-table()

#bibliography("refs.yml", title: "References", style: "ieee")
