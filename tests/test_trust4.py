"""Issue 29, third confirming pass: the benchmarks' and the multiverse's arguments, the explorer's vehicle.

Each ``test_c3_<N>_...`` is named after break N of the pass (docs/reliability.md, "third confirming");
each failed on the code before its fix. In-process only: the benchmark scripts are imported and
their ``main`` called, with :func:`qcar_lib.studies.multiverse.study.run` replaced by a stub where a
run would take minutes (the stub returns rows as the engine does; what is tested is what the script
does with its arguments and files).
"""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def full(tmp_path, monkeypatch):
    """benchmarks/multiverse_full.py with its committed record and build folder moved under tmp_path."""
    mod = _load("multiverse_full")
    committed = tmp_path / "benchmarks" / "multiverse_full.json"
    committed.parent.mkdir()
    committed.write_text(json.dumps({"default": {"complete": True, "readings_done": 184320}}) + "\n")
    monkeypatch.setattr(mod, "OUT", committed.resolve())
    for name in ("TRIAL_OUT", "PROGRESS_OUT"):
        if hasattr(mod, name):
            monkeypatch.setattr(mod, name, tmp_path / "build" / getattr(mod, name).name)
    calls = []

    def fake_run(indices, **kwargs):
        calls.append(list(indices))
        return [{"status": "failed"} for _ in indices]

    from qcar_lib.studies.multiverse import study

    monkeypatch.setattr(study, "run", fake_run)
    mod.calls = calls
    mod.committed = committed
    return mod


def _refused(mod, argv, capsys, *words, code=2):
    with pytest.raises(SystemExit) as exc:
        mod.main(argv)
    err = capsys.readouterr().err + (exc.value.code if isinstance(exc.value.code, str) else "")
    assert (exc.value.code if isinstance(exc.value.code, int) else 1) == code, err
    assert "Traceback" not in err and len(err.strip().splitlines()[-1]) < 600, err
    for w in words:
        assert w in err, (w, err)
    return err


# ---------------------------------------------------------------- 1: a trial never replaces the committed record


def test_c3_1_a_limited_run_leaves_the_committed_full_run_record_alone(full, capsys):
    before = full.committed.read_text()
    assert full.main(["--limit", "10", "--block", "10"]) == 0
    assert full.committed.read_text() == before
    trial = json.loads(full.TRIAL_OUT.read_text())["default"]
    assert trial["readings_done"] == 10 and trial["complete"] is False and "--limit 10" in trial["command"]


def test_c3_1_a_limited_run_refuses_the_committed_record_as_out(full, capsys):
    before = full.committed.read_text()
    _refused(full, ["--limit", "10", "--out", str(full.committed)], capsys, "--out", "--limit 10", "whole run")
    assert full.committed.read_text() == before and full.calls == []


def test_c3_1_a_whole_run_stopped_early_leaves_the_committed_record_alone(full, monkeypatch, capsys):
    before = full.committed.read_text()
    from qcar_lib.studies.multiverse import study

    seen = []

    def stop_after_one(indices, **kwargs):
        if seen:
            raise KeyboardInterrupt
        seen.append(1)
        return [{"status": "failed"} for _ in indices]

    monkeypatch.setattr(study, "run", stop_after_one)
    assert full.main(["--block", "100000"]) == 130
    assert "interrupted" in capsys.readouterr().err and full.committed.read_text() == before
    assert json.loads(full.PROGRESS_OUT.read_text())["default"]["readings_done"] == 100000


# ---------------------------------------------------------------- 2, 3: every number checked, one line each


@pytest.mark.parametrize("argv, words", [
    (["--limit", "-5"], ["--limit", "'-5'", "1 <= --limit <= 184320"]),
    (["--limit", "0"], ["--limit", "'0'", "1 <= --limit"]),
    (["--limit", "184321"], ["--limit", "'184321'", "<= 184320"]),
    (["--limit", "1e3"], ["--limit", "'1e3'", "whole number"]),
    (["--block", "-5"], ["--block", "'-5'", "--block >= 1"]),
    (["--block", "0"], ["--block", "'0'", "--block >= 1"]),
    (["--shards", "0"], ["--shards", "'0'", "--shards >= 1"]),
    (["--shard", "-1"], ["--shard", "'-1'", "--shard >= 0"]),
    (["--shards", "2", "--shard", "5"], ["--shard = 5", "0 <= --shard <= 1", "--shards = 2"]),
    (["--shard", "1"], ["--shard = 1", "0 <= --shard <= 0"]),
    (["--merge"], ["--merge", "--shards = 1", "K >= 2"]),
    (["--out", "/proc/x.json"], ["--out", "/proc/x.json", "cannot write"]),
])
def test_c3_2_3_bad_numbers_and_paths_refused_before_any_reading(full, capsys, argv, words):
    _refused(full, argv, capsys, *words)
    assert full.calls == []


def test_c3_3_out_under_a_file_is_refused_before_any_reading(full, capsys, tmp_path):
    (tmp_path / "f").write_text("x")
    _refused(full, ["--out", str(tmp_path / "f" / "r.json")], capsys, "--out", "not a folder")
    assert full.calls == []


@pytest.mark.parametrize("text, words", [("{not json", ["is not a JSON record"]), ("[1, 2]", ["holds a JSON list"])])
def test_c3_3_an_existing_out_that_is_not_a_record_is_refused_unchanged(full, capsys, tmp_path, text, words):
    out = tmp_path / "r.json"
    out.write_text(text)
    _refused(full, ["--out", str(out)], capsys, "--out", str(out), *words, code=1)
    assert out.read_text() == text and full.calls == []


def test_c3_3_merge_with_missing_shards_names_them(full, capsys, tmp_path):
    out = tmp_path / "r.json"
    (tmp_path / "r.shard0.json").write_text(json.dumps({"default": {}}))
    _refused(full, ["--merge", "--shards", "3", "--out", str(out)], capsys, "r.shard1.json", "r.shard2.json",
             "missing", code=1)
    assert not out.exists()


def test_c3_3_merge_of_shards_of_the_other_kind_is_refused(full, capsys, tmp_path):
    out = tmp_path / "r.json"
    for i in range(2):
        (tmp_path / f"r.shard{i}.json").write_text(json.dumps({"default": {}}))
    _refused(full, ["--merge", "--shards", "2", "--all-claims", "--out", str(out)], capsys,
             "no 'all_claims' entry", "r.shard0.json", code=1)


def test_c3_3_sharded_trial_then_merge_round_trips(full, capsys, tmp_path):
    out = tmp_path / "r.json"
    for i in range(2):
        assert full.main(["--limit", "30", "--block", "10", "--shards", "2", "--shard", str(i), "--out", str(out)]) == 0
    assert full.main(["--merge", "--shards", "2", "--out", str(out)]) == 0
    entry = json.loads(out.read_text())["default"]
    assert entry["readings_done"] == 30 and entry["statuses"]["failed"] == 30 and entry["complete"] is False
    assert sorted(i for c in full.calls for i in c) == sorted(full.sibling_order()[:30])


def test_c3_3_merge_of_unfinished_shards_never_replaces_the_committed_record(full, capsys, tmp_path):
    before = full.committed.read_text()
    for i in range(2):
        full.main(["--limit", "20", "--block", "10", "--shards", "2", "--shard", str(i), "--out", str(tmp_path / "t.json")])
        (full.committed.parent / f"multiverse_full.shard{i}.json").write_text(
            (tmp_path / f"t.shard{i}.json").read_text())
    _refused(full, ["--merge", "--shards", "2"], capsys, "whole run", "unfinished", code=1)
    assert full.committed.read_text() == before


# ---------------------------------------------------------------- 4: bench_tests.py --runs


@pytest.mark.parametrize("runs", ["0", "-1", "two"])
def test_c3_4_bench_tests_runs_below_one_is_an_argparse_error(runs, capsys, monkeypatch):
    mod = _load("bench_tests")
    monkeypatch.setattr(mod, "one_run", lambda target: pytest.fail("a run started"))
    with pytest.raises(SystemExit) as exc:
        mod.main(["--runs", runs])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "argument --runs" in err and repr(runs) in err and ">= 1" in err


# ---------------------------------------------------------------- 5: --output spelled .PARQUET


@pytest.mark.parametrize("name", ["c.PARQUET", "c.Parquet", "c.parqueT"])
def test_c3_5_output_with_an_upper_case_suffix_is_refused_it_would_share_the_sidecars(tmp_path, capsys, name):
    from qcar_lib import multiverse

    with pytest.raises(ValueError, match=r"--output = .*lower case.*c\.parquet"):
        multiverse.check_output(tmp_path / name)
    with pytest.raises(SystemExit) as exc:
        multiverse.main(["--output", str(tmp_path / name), "--limit", "1", "--local-workers", "0"])
    assert exc.value.code == 2 and name in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_c3_5_output_with_the_lower_case_suffix_is_accepted_and_names_its_own_sidecars(tmp_path):
    from qcar_lib import multiverse

    out = multiverse.check_output(tmp_path / "c.parquet")
    assert multiverse.dataset_folder(out) == tmp_path / "c.parts" and list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- 6, 9: the explorer's vehicle, rho, K_obs, iso_class


def test_c3_6_explorer_compute_refuses_a_wheel_of_a_billion_kg_before_simulating(monkeypatch):
    from qcar_lib.studies import explorer

    monkeypatch.setattr(explorer, "run_scenarios", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(ValueError, match=r"^mw = 1000000000\.0 kg: expected .*factor 1e\+06 of Table 2\.1's 59\.0, "
                                         r"i\.e\. in \[5\.9e-05, 5\.9e\+07\]"):
        explorer.compute({"mw": 1e9})


@pytest.mark.parametrize("name, value", [
    ("mb", 290e7), ("mw", 59e-7), ("kb", 1e12), ("kw", 0.1), ("cb", 1e10), ("cb", 1e-4),  # masses, springs, damper
    ("mb", 1e-320), ("kw", -190000.0),
])
def test_c3_6_explorer_refuses_every_vehicle_parameter_by_the_notebooks_rule(name, value):
    from qcar_lib.pipeline import notebook_params
    from qcar_lib.studies import explorer

    rule = {p.name: p.rule for p in notebook_params.VEHICLE}[name]
    expected = rule(value)
    assert expected  # the notebook refuses it too, with these words
    with pytest.raises(ValueError) as exc:
        explorer.design_of({name: value})
    assert str(exc.value).startswith(f"{name} = {value!r} ") and expected in str(exc.value)


@pytest.mark.parametrize("name, factor", [("mb", 1e6), ("mw", 1e-6), ("kb", 0.5), ("cb", 2.0)])
def test_c3_6_explorer_accepts_vehicles_within_the_factor(name, factor):
    from qcar_lib.studies import explorer

    nominal = explorer.THESIS[name]
    assert explorer._check_setting({name: nominal * factor})[name] == nominal * factor


def test_c3_9_explorer_keeps_section_5_1_3s_negative_rho():
    from qcar_lib.studies import explorer

    design, _ = explorer.design_of({"rho": -1e5})
    assert design.controller("pismc").rho == -1e5


@pytest.mark.parametrize("setting, match", [
    ({"rho": 0.0}, r"^rho = 0\.0: expected a finite non-zero number"),
    ({"K_obs": 0.0}, r"^K_obs must be a finite positive number; got 0\.0"),
    ({"K_obs": -1e-3}, r"^K_obs must be a finite positive number; got -0\.001"),
    ({"K_obs": 1e-320}, r"^K_obs must be a positive normal number"),
])
def test_c3_9_explorer_refuses_rho_zero_and_k_obs_not_positive_as_the_notebooks_do(setting, match):
    from qcar_lib.studies import explorer

    with pytest.raises(ValueError, match=match):
        explorer.design_of(setting)


def test_c3_9_explorer_iso_class_in_lower_case_is_the_same_road():
    from qcar_lib.studies import explorer

    import numpy as np

    t = np.linspace(0.0, 5.0, 501)
    lower = explorer.design_of({"road": "iso8608", "iso_class": "c"})[1]["fig5_1"]
    upper = explorer.design_of({"road": "iso8608", "iso_class": "C"})[1]["fig5_1"]
    assert np.array_equal(lower.height(t), upper.height(t)) and np.ptp(upper.height(t)) > 0


# ---------------------------------------------------------------- 7: glob characters in make's path variables


def _make(*args, **env):
    import os
    import subprocess

    e = {k: v for k, v in os.environ.items() if k not in ("QCAR_OUTPUT_DIR", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    e.update(env)
    return subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), *args], env=e, capture_output=True,
                          text=True, timeout=120)


needs_make = pytest.mark.skipif(__import__("shutil").which("make") is None, reason="needs make")


@pytest.mark.integration  # runs make
@needs_make
@pytest.mark.parametrize("var, value, char", [("OUT", "{tmp}/w*", "*"), ("OUT", "{tmp}/w?", "?"),
                                              ("OUT", "{tmp}/w[a]", "["), ("QCAR_OUTPUT_DIR", "{tmp}/w*", "*"),
                                              ("NBDIR", "note*", "*")])
def test_c3_7_glob_characters_in_make_paths_are_refused_before_any_recipe(var, value, char, tmp_path):
    value = value.format(tmp=tmp_path)
    victim = tmp_path / "wa" / "build" / "manifest"  # what the glob would have named
    victim.mkdir(parents=True)
    for target in ("figures-locked", "clean"):
        r = _make(target, QCAR_OUTPUT_DIR=value) if var == "QCAR_OUTPUT_DIR" else _make(target, f"{var}={value}")
        assert r.returncode != 0 and f"{var} = '{value}' has a {char}" in r.stderr, r.stdout + r.stderr
        assert victim.is_dir()


@pytest.mark.integration  # runs make -n
@needs_make
def test_c3_7_figures_locked_quotes_every_manifest_and_notebook(tmp_path):
    r = _make("-n", "figures-locked", f"OUT={tmp_path}")  # -n runs the $(MAKE) line (and --summary: "NOT BUILT")
    line = next(x for x in r.stdout.splitlines() if "-k -j" in x)
    assert f"'{tmp_path}/build/manifest/04_simulations.json'" in line and f" {tmp_path}/build" not in line
    verify = next(x for x in r.stdout.splitlines() if "--verify" in x)
    assert "'notebooks/01_model.ipynb'" in verify
    assert not (tmp_path / "build").exists()


# ---------------------------------------------------------------- 8: a seed too large says the range


@pytest.mark.parametrize("stem, name, value", [("A3_multiverse", "seed", 99999999999999999999999),
                                               ("A3_multiverse", "seed", 2 ** 63), ("A3_multiverse", "seed", -1),
                                               ("A1_tuning", "seed", 2 ** 64), ("03_observer", "noise_seed", 10 ** 30)])
def test_c3_8_a_seed_out_of_range_is_refused_naming_the_accepted_range(stem, name, value):
    from qcar_lib.pipeline import notebook_params as params

    ns = params.defaults(stem)
    ns[name] = value
    with pytest.raises(params.ParameterError) as exc:
        params.check(stem, ns)
    assert f"{name} = {value}: expected a whole number in [0, 2**63 - 1] = [0, 9223372036854775807]" in str(exc.value)


def test_c3_8_the_largest_seed_is_accepted():
    from qcar_lib.pipeline import notebook_params as params

    ns = params.defaults("A3_multiverse")
    ns["seed"] = 2 ** 63 - 1
    assert params.check("A3_multiverse", ns)


# ---------------------------------------------------------------- 9: Ctrl-C after every reading was run


def _part(folder, n):
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder.mkdir(parents=True, exist_ok=True)
    k = len(list(folder.glob("part-*.parquet")))
    pq.write_table(pa.Table.from_pylist([{"index": i} for i in range(n)]), folder / f"part-{k:06d}.parquet")


@pytest.mark.parametrize("on_disk, words", [
    ([2, 2], ["interrupted after every reading was run: all 4 readings are in 2 chunk(s)", "were not written",
              "--resume to write them (no reading is run again)"]),
    ([2], ["interrupted; 1 finished chunk(s) kept", "(2 of 4 readings; nothing written to", "--resume to continue"]),
])
def test_c3_9_ctrl_c_in_the_run_says_whether_every_reading_is_on_disk(tmp_path, monkeypatch, capsys, on_disk, words):
    from qcar_lib import multiverse

    def interrupted(**kw):
        for n in on_disk:
            _part(kw["dataset"], n)
        raise KeyboardInterrupt

    monkeypatch.setattr(multiverse, "run", interrupted)
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--limit", "4", "--local-workers", "0", "--output", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err
    assert all(w in err for w in words) and "Traceback" not in err, err
    assert not out.exists()


def test_c3_9_ctrl_c_while_summarizing_is_one_line_and_writes_neither_file(tmp_path, monkeypatch, capsys):
    # before: a KeyboardInterrupt traceback from influence(), after the Parquet file was already written
    from qcar_lib import multiverse

    def every_row(**kw):
        _part(kw["dataset"], 4)
        return [{"index": i, "status": "failed"} for i in range(4)]

    def stop(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(multiverse, "run", every_row)
    monkeypatch.setattr(multiverse, "summarize", stop)
    out = tmp_path / "rows.parquet"
    assert multiverse.main(["--limit", "4", "--local-workers", "0", "--output", str(out), "--quiet"]) == 130
    err = capsys.readouterr().err
    assert "all 4 readings are in 1 chunk(s)" in err and "Traceback" not in err, err
    assert not out.exists() and not (tmp_path / "rows.summary.json").exists()


# ---------------------------------------------------------------- found by this pass's own confirming cases


def test_c3_own_merge_of_shards_that_ran_no_block_names_what_is_missing(full, capsys, tmp_path):
    # before: KeyError 'readings_done'
    for i in range(2):
        (tmp_path / f"r.shard{i}.json").write_text(json.dumps({"default": {}}))
    _refused(full, ["--merge", "--shards", "2", "--out", str(tmp_path / "r.json")], capsys,
             "r.shard0.json (no readings_done", code=1)


def test_c3_own_more_shards_than_blocks_is_refused(full, capsys):
    # before: `--limit 20 --block 10 --shards 3 --shard 2` ran nothing, wrote nothing, exit 0
    _refused(full, ["--limit", "20", "--block", "10", "--shards", "3", "--shard", "2"], capsys,
             "--shards = 3", "2 block(s) of --block 10", "1 <= --shards <= 2")
    assert full.calls == []


def test_c3_own_an_unwritable_progress_record_is_refused_before_any_reading(full, capsys, tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    monkeypatch.setattr(full, "PROGRESS_OUT", tmp_path / "file" / "progress.json")
    _refused(full, [], capsys, "progress.json", "not a folder")
    assert full.calls == []


# ---------------------------------------------------------------- --command: the one command a user runs, timed


@pytest.fixture
def command(full, tmp_path, monkeypatch):
    """``full`` with the child command replaced by one that writes a summary (or fails)."""
    monkeypatch.setattr(full, "COMMAND_DIR", tmp_path / "build" / "full")
    full.commands, full.returncode = [], 0

    def fake(cmd, **kwargs):
        full.commands.append(cmd)
        out = Path(cmd[cmd.index("--output") + 1])
        n = int(cmd[cmd.index("--limit") + 1]) if "--limit" in cmd else 184320
        counts = {"reproduced": 2, "partly reproduced": 1, "not reproduced": n - 5, "not testable": 0, "failed": 2}
        out.with_name(out.stem + ".summary.json").write_text(json.dumps({
            "n_readings": n, "status_counts": {"built": n - 2, "failed": 1, "unstable": 1, "task failed": 0},
            "claims": {"C1": {"counts": counts}}}))

        class Done:
            returncode = full.returncode
        return Done()

    from qcar_lib.pipeline import child_group

    monkeypatch.setattr(child_group, "run_in_group", fake)  # how the child is started (its own process group)
    return full


def test_command_mode_times_the_multiverse_command_and_records_its_summary(command, capsys):
    before = command.committed.read_text()
    assert command.main(["--command", "--limit", "10"]) == 0
    (cmd,) = command.commands
    assert cmd[1:5] == ["-m", "qcar_lib.multiverse", "--limit", "10"] and "--restart" in cmd
    entry = json.loads(command.TRIAL_OUT.read_text())["default"]
    assert entry["command"] == "python -m qcar_lib.multiverse --limit 10" and entry["complete"] is False
    assert entry["statuses"] == {"built": 8, "failed": 1, "unstable": 1, "task failed": 0}
    assert entry["verdicts_over_built"] == {"C1": {"not reproduced": 5, "not testable": 0,
                                                   "partly reproduced": 1, "reproduced": 2}}
    assert command.committed.read_text() == before  # a trial never replaces the committed record


def test_command_mode_whole_run_replaces_the_committed_record(command, capsys):
    assert command.main(["--command", "--all-claims"]) == 0
    assert command.commands[0][3:5] == ["--full", "--all-claims"]
    record = json.loads(command.committed.read_text())
    assert record["all_claims"]["complete"] is True and record["all_claims"]["readings_done"] == 184320
    assert record["default"] == {"complete": True, "readings_done": 184320}  # the other entry kept


def test_command_mode_a_failing_command_leaves_the_record_and_passes_its_status(command, capsys):
    before = command.committed.read_text()
    command.returncode = 3
    assert command.main(["--command"]) == 3
    assert "exited 3" in capsys.readouterr().err and command.committed.read_text() == before


def test_command_mode_refuses_shards(full, capsys):
    _refused(full, ["--command", "--shards", "2"], capsys, "--command", "--shards")
