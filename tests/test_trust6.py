"""The fifth confirming pass of issue 29 (docs/reliability.md, "fifth confirming"): each break fixed, with a
test ``test_c5_<N>_*`` that fails on the code before the fix."""

from __future__ import annotations

import json

import pytest

from qcar_lib import multiverse

RUN2 = ["--limit", "2", "--local-workers", "0", "--quiet"]


def test_c5_1_a_user_summary_beside_the_output_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "g.parquet"
    theirs = tmp_path / "g.summary.json"
    theirs.write_text('{"mine": 1}\n')
    with pytest.raises(SystemExit) as e:
        multiverse.main(RUN2 + ["--output", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "g.summary.json" in err and "did not write it" in err and "--restart" in err, err
    assert theirs.read_text() == '{"mine": 1}\n' and not out.exists()
    # the command's own summary carries the mark and is recognised; --restart replaces a foreign one
    assert multiverse.main(RUN2 + ["--output", str(out), "--restart"]) == 0
    held = json.loads(theirs.read_text())
    assert held[multiverse.SUMMARY_MARK] == multiverse.WRITTEN_BY.decode()
    assert multiverse._summary_ours(theirs)


def test_c5_2_a_finished_run_is_not_replaced_after_its_dataset_folder_is_deleted(tmp_path, capsys):
    import shutil

    out = tmp_path / "x.parquet"
    assert multiverse.main(RUN2 + ["--output", str(out)]) == 0
    before = out.read_bytes(), out.with_name("x.summary.json").read_text()
    shutil.rmtree(multiverse.dataset_folder(out))
    capsys.readouterr()
    for extra in ([], ["--resume"]):  # --resume has no run left to continue
        with pytest.raises(SystemExit) as e:
            multiverse.main(RUN2 + ["--output", str(out)] + extra)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "finished run" in err and "--restart" in err and "is gone" in err, err
    assert (out.read_bytes(), out.with_name("x.summary.json").read_text()) == before
    assert multiverse.main(RUN2 + ["--output", str(out), "--restart"]) == 0


def test_c5_2_the_a3_notebooks_parquet_under_a_side_folder_is_not_replaced(tmp_path):
    from qcar_lib.studies.multiverse import study

    a3 = tmp_path / "side" / "results" / "A3_multiverse.parquet"
    a3.parent.mkdir(parents=True)
    study.write_parquet(study.run(limit=1, local_workers=0), a3)  # as the A3 notebook writes it
    with pytest.raises(ValueError, match="finished run.*--restart"):
        multiverse.check_output(a3)
    assert multiverse.check_output(a3, restart=True) == a3


def test_c5_2_resume_of_the_held_run_still_writes_its_files(tmp_path):
    out = tmp_path / "x.parquet"
    assert multiverse.main(RUN2 + ["--output", str(out)]) == 0
    assert multiverse.main(RUN2 + ["--output", str(out), "--resume"]) == 0
