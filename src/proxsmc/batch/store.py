"""A sweep's folder: the manifest, one Parquet file per finished chunk, the merged table.

::

    DIR/sweep.json                 what the sweep is (a resume must match it)
    DIR/chunks/chunk-000123.parquet  runs of chunk 123, written atomically when it is done
    DIR/runs.parquet               all runs in run order, merged at the end

A chunk file exists only when its chunk is complete, so resuming computes exactly the
chunks that have no file.
"""

from __future__ import annotations

import json
from pathlib import Path

from .._files import atomic_write
from ..io import atomic_write_bytes
from ..params import ParameterError
from .spec import SweepSpec

__all__ = ["SweepStore", "SweepMismatch"]

FORMAT = 1


class SweepMismatch(ParameterError):
    """The folder holds another sweep (other scenario, keys, samples, seed or laws)."""


class SweepStore:
    def __init__(self, out, spec: SweepSpec):
        self.dir = Path(out)
        self.spec = spec
        self.chunks_dir = self.dir / "chunks"

    @property
    def manifest_path(self) -> Path:
        return self.dir / "sweep.json"

    def chunk_path(self, c: int) -> Path:
        return self.chunks_dir / f"chunk-{c:06d}.parquet"

    def open(self) -> None:
        """Create the folder and manifest, or check that the folder holds this very sweep."""
        want = self.spec.manifest()
        if self.manifest_path.exists():
            try:
                have = json.loads(self.manifest_path.read_text())
            except (OSError, ValueError) as exc:
                raise SweepMismatch(f"{self.manifest_path}: unreadable ({exc}); use another "
                                    "--out folder") from None
            if have.get("format") != FORMAT:
                raise SweepMismatch(f"{self.dir} was written by another version of proxsmc "
                                    f"sweep (format {have.get('format')!r}); use another folder")
            for key, value in want.items():
                if key == "scenario_source":
                    continue
                if have.get(key) != value:
                    raise SweepMismatch(
                        f"{self.dir} holds another sweep ({key}: {have.get(key)!r} there, "
                        f"{value!r} now); resume only with the same scenario, --vary, "
                        "--samples, --seed and --chunk-size, or use another --out folder")
            return
        if self.chunks_dir.exists() or (self.dir / "runs.parquet").exists():
            raise SweepMismatch(f"{self.dir} has sweep results but no sweep.json; use "
                                "another --out folder")
        from .._version import __version__

        self.dir.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "proxsmc": __version__, **want,
               "scenario_toml": self.spec.scenario_toml()}
        text = json.dumps(doc, indent=2) + "\n"
        atomic_write(self.manifest_path, lambda fh: fh.write(text))

    def done_chunks(self) -> set[int]:
        """Chunks whose file is present with the right number of rows."""
        import pyarrow.parquet as pq

        done = set()
        if not self.chunks_dir.is_dir():
            return done
        for p in self.chunks_dir.glob("chunk-*.parquet"):
            try:
                c = int(p.stem.split("-")[1])
            except (IndexError, ValueError):
                continue
            if not 0 <= c < self.spec.n_chunks:
                continue
            start, stop = self.spec.chunk_bounds(c)
            try:
                rows = pq.read_metadata(p).num_rows
            except Exception:  # noqa: BLE001 - an unreadable file is recomputed
                continue
            if rows == stop - start:
                done.add(c)
        return done

    def write_chunk(self, c: int, df) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(df, preserve_index=False)
        self.chunks_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.chunk_path(c), lambda fh: pq.write_table(table, fh))

    def read_chunk(self, c: int):
        import pyarrow.parquet as pq

        return pq.read_table(self.chunk_path(c)).to_pandas()

    def merge(self):
        """All chunks, in run order, as one DataFrame; also written to ``runs.parquet``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        tables = [pq.read_table(self.chunk_path(c)) for c in range(self.spec.n_chunks)]
        table = pa.concat_tables(tables)
        atomic_write_bytes(self.dir / "runs.parquet", lambda fh: pq.write_table(table, fh))
        return table.to_pandas()
