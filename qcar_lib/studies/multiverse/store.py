"""The multiverse's partitioned Parquet dataset: one part file per finished chunk, so a killed run resumes.

A run of :func:`qcar_lib.studies.multiverse.study.run` given a ``dataset`` folder writes each chunk
of rows, as soon as it is finished, to ``part-NNNNNN.parquet`` in that folder, through the
project's publishing writer (:func:`qcar_lib.publish.outputs._atomic_path_write`: a temporary
file in the same folder, the mode of an ordinary file, then an atomic rename), so a part file
under its final name is always whole. ``_run.json`` (written first, the same way) records what the
run is (:func:`run_identity`: the seed, the limit or the full factorial, ``all_claims``, the
vehicle parameters, the readings' count and a digest of their list, the code's hash); each part
file carries the same key in its Parquet metadata. A resumed run (``resume=True``) takes
the rows of every part that reads back whole, of this run, and runs only the readings left; a
dataset of another run is refused, naming what differs. The folder is pyarrow's dataset form:
``pyarrow.dataset.dataset(folder)`` (or pandas, polars, DuckDB) reads every part as one table (names
starting with ``_`` or ``.``, the record and the set-aside files, are not data to them).

A part that does not read back (a file cut short by a full disk, or copied half-way) is not taken
as done: it is set aside as ``_broken-<name>`` and its readings are run again; a stray temporary
file of the writer (``.part-*.tmp``, left by a process killed while writing) is removed.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np

__all__ = ["MANIFEST", "DatasetExists", "ForeignDataset", "run_identity", "Dataset"]

#: the file naming the run a dataset holds (in the dataset's folder)
MANIFEST = "_run.json"
_PART = re.compile(r"^part-(\d{6})\.parquet$")
_KEY = b"qcar_multiverse_run"
#: the identity's entries compared on resume (``code`` has its own, clearer message)
_COMPARED = ("seed", "full", "limit", "indices", "n_readings", "indices_sha256", "all_claims", "params",
             "n_full_factorial", "code")


class DatasetExists(FileExistsError):
    """The dataset folder already holds a run and neither ``resume`` nor ``restart`` was asked."""


class ForeignDataset(ValueError):
    """``resume`` on a dataset that holds a different run (another seed, limit, claims, parameters or code)."""


def run_identity(indices, seed: int, limit, all_claims: bool, params, explicit: bool = False) -> dict:
    """What a run is, as recorded in its dataset's ``_run.json`` and compared by ``--resume``.

    Parameters
    ----------
    indices : sequence of int
        The readings of the run, in the order visited.
    seed : int
        Seed of the order.
    limit : int or None
        ``--limit`` (None: the full factorial).
    all_claims : bool
        Whether the refined-step runs of C8 and C9 are run.
    params : dict or None
        Vehicle parameters (None: Table 2.1); recorded resolved, every field with its SI value.
    explicit : bool
        The readings were given by number, not taken from the order.

    Returns
    -------
    dict
        ``seed``, ``full``, ``limit``, ``indices`` (``"order"`` or ``"explicit"``), ``n_readings``,
        ``indices_sha256``, ``all_claims``, ``params``, ``n_full_factorial`` and ``code``
        (:func:`qcar_lib.publish.provenance.library_hash`: a hash of the package's sources).
    """
    import dataclasses

    from ...model.quarter_car import QuarterCarParams
    from ...publish.provenance import library_hash
    from .readings import n_readings

    arr = np.asarray(list(indices), dtype=np.int64)
    return {"seed": int(seed), "full": limit is None and not explicit, "limit": None if limit is None else int(limit),
            "indices": "explicit" if explicit else "order", "n_readings": int(arr.size),
            "indices_sha256": hashlib.sha256(arr.tobytes()).hexdigest(), "all_claims": bool(all_claims),
            "params": dataclasses.asdict(QuarterCarParams(**(params or {}))),
            "n_full_factorial": n_readings(), "code": library_hash()}


def _key(identity: dict) -> str:
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


class Dataset:
    """A folder of part files of one run (see the module's docstring).

    Parameters
    ----------
    folder : str or os.PathLike
        The dataset's folder (made when missing).
    identity : dict
        :func:`run_identity` of the run.
    resume : bool
        Continue the run held in ``folder``: its whole parts are kept.
    restart : bool
        Discard the run held in ``folder`` (its part files and ``_run.json`` only) and start over.

    Raises
    ------
    DatasetExists
        ``folder`` holds a run and neither ``resume`` nor ``restart`` is set.
    ForeignDataset
        ``resume`` and ``folder`` holds another run, naming what differs.
    ValueError
        ``folder`` is a file, or a folder that holds other files but no ``_run.json``.
    """

    def __init__(self, folder, identity: dict, resume: bool = False, restart: bool = False):
        self.folder = Path(folder)
        self.identity = identity
        self.key = _key(identity)
        shown = f"{str(self.folder)!r:.300}"
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(f"dataset = {shown} is a file; expected a folder for the run's part files")
        manifest = self.folder / MANIFEST
        ours = self._parts() + sorted(self.folder.glob(".part-*.tmp")) if self.folder.is_dir() else []
        if self.folder.is_dir() and not manifest.exists():
            others = [p.name for p in self.folder.iterdir() if p not in ours]
            if others:
                raise ValueError(f"dataset = {shown} holds files that are not a multiverse run's (no {MANIFEST}; "
                                 f"e.g. {others[0]!r:.100}); expected a new folder or one written by a run")
        if manifest.exists() and not resume and not self._parts() and not list(self.folder.glob("_broken-part-*")):
            # a run that stopped before its first chunk (an unreachable scheduler, a bad reading of the
            # options) holds nothing to keep: its record is not "a run" that needs --resume or --restart
            for p in ours:
                p.unlink()
            manifest.unlink()
        if manifest.exists():
            if restart:
                for p in ours + sorted(self.folder.glob("_broken-part-*.parquet")):
                    p.unlink()
                manifest.unlink()
            elif not resume:
                raise DatasetExists(f"dataset = {shown} already holds a run ({len(self._parts())} part file(s)); "
                                    "expected --resume to continue it or --restart to discard it and start over")
            else:
                self._check_same_run(manifest)
        if not manifest.exists():
            from ...publish.outputs import atomic_write_text

            self.folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(manifest, json.dumps(identity, indent=2, sort_keys=True) + "\n")
        for tmp in self.folder.glob(".part-*.tmp"):  # the writer's temporary file of a killed process
            tmp.unlink()
        nums = [int(_PART.match(p.name).group(1)) for p in self._parts()]
        self._next = max(nums, default=-1) + 1

    def _parts(self) -> list[Path]:
        return sorted(p for p in self.folder.glob("part-*.parquet") if _PART.match(p.name)) \
            if self.folder.is_dir() else []

    def _check_same_run(self, manifest: Path) -> None:
        shown = f"{str(self.folder)!r:.300}"
        try:
            held = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ForeignDataset(f"dataset = {shown}: its {MANIFEST} cannot be read ({exc}); expected the "
                                 "record of a multiverse run (--restart discards it)") from None
        if not isinstance(held, dict):
            held = {}
        diff = [k for k in _COMPARED if held.get(k) != self.identity.get(k)]
        if diff:
            what = "; ".join(f"{k}: {held.get(k)!r:.80} there, {self.identity.get(k)!r:.80} here" for k in diff)
            raise ForeignDataset(f"--resume: dataset = {shown} holds a different run ({what}); expected the same "
                                 "seed, limit or --full, --all-claims, vehicle parameters and code as the run that "
                                 "wrote it (or --restart to discard it)")

    def done(self) -> list[dict]:
        """The rows of every part that reads back whole and belongs to this run (a broken one is set aside)."""
        import pyarrow.parquet as pq

        rows = []
        for p in self._parts():
            try:
                table = pq.read_table(p)
                ok = (table.schema.metadata or {}).get(_KEY) == self.key.encode()
            except Exception:  # noqa: BLE001 - any file that does not read back is not done
                ok = False
            if not ok:
                p.replace(p.with_name("_broken-" + p.name))
                continue
            rows.extend(table.to_pylist())
        return rows

    def write(self, rows: list[dict]) -> Path:
        """Write one finished chunk's rows as the next part file, atomically; returns its path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from ...publish.outputs import _atomic_path_write

        path = self.folder / f"part-{self._next:06d}.parquet"
        self._next += 1
        table = pa.Table.from_pylist(rows)
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), _KEY: self.key.encode()})
        _atomic_path_write(path, lambda tmp: pq.write_table(table, tmp))
        return path
