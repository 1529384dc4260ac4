"""`amt-hil sweep`: run a campaign into a folder, resumably.

    DIR/manifest.json      what made the folder: campaign file hash, seed, variants, chunk size,
                           the TCU's number format (and `param_rounding`: the float64 TCU's
                           parameters rounded, a conditioning floor), code version; a resume
                           must match it
    DIR/chunks/*.parquet   one file per finished chunk (written whole, then renamed)
    DIR/results.parquet    every row, ordered by variant, base (campaign order) and shift
    DIR/summary.json       per shift type: count, pass rate, p50 / p95 / worst of each metric
    DIR/worst/<metric>/    the worst variant per metric as an `amt-hil sim` run folder
                           (scenario.toml reruns it exactly), with its plot
    DIR/plots/             a histogram per metric, each metric against each factor

The design is drawn and checked once, here, for every variant (a bad variant fails the sweep
before anything runs, naming it). Rows depend only on the campaign, its seed and the variant
index: the same for any engine, number of workers and chunk size (tested). Ctrl-C keeps every
finished chunk; `--resume` runs only the missing ones.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blocks.errors import InputError
from blocks.params import ParamError
from controller.fixedrecords import check_fits_all
from controller.variants import DEFAULT_VARIANT, FLOAT_TYPES, check_rounding, check_variant
from hil.campaigns.batch import tcu_params_of
from hil.campaigns.design import design_columns, noise_seeds
from hil.campaigns.engines import check_engine, default_jobs, local_workers, run_engine
from hil.campaigns.variants import Template, VariantBatch
from hil.campaigns.worker import Chunk, TcuChoice, plan_chunks
from hil.runs.outputs import write_json_whole, write_whole
from hil.runs.provenance import code_version

MANIFEST = "manifest.json"
RESULTS = "results.parquet"
CHUNK_DIR = "chunks"
DEFAULT_CHUNK = 250  # variants per task: hundreds, so that a task's overhead is small against its work
CHECK_BLOCK = 20_000  # variants checked at once (bounds the memory of the vectorised checks)
_MATCH = ("campaign_sha256", "seed", "variants", "chunk_size", "sources_sha256", "tcu_variant", "param_rounding")


class SweepError(InputError):
    """The output folder cannot take this sweep (one line)."""


@dataclass
class SweepOutcome:
    out: Path
    n_chunks: int
    n_run: int  # chunks run by this call (the rest were there already)
    wall_s: float
    variants_per_s: float | None
    table: object  # pyarrow Table of all rows
    done_at: list  # (s since the engine started, variants) per chunk run, in completion order

    def steady_variants_per_s(self, skip: int) -> float | None:
        """The rate once the first `skip` chunks are in (worker start-up and warm-up excluded)."""
        if len(self.done_at) <= skip:
            return None
        t0 = self.done_at[skip - 1][0] if skip else 0.0
        n = sum(v for _, v in self.done_at[skip:])
        dt = self.done_at[-1][0] - t0
        return n / dt if dt > 0 else None


def _manifest(campaign, chunk_size: int, n_chunks: int, tcu_variant: str = DEFAULT_VARIANT,
              round_params: str | None = None) -> dict:
    code = code_version()
    return {
        "campaign": campaign.name, "campaign_source": campaign.source, "campaign_sha256": campaign.sha256,
        "method": campaign.method, "seed": campaign.seed, "variants": campaign.variants,
        "bases": [b.name for b in campaign.bases], "factors": [f.key for f in campaign.factors],
        "chunk_size": chunk_size, "n_chunks": n_chunks, "tcu_variant": tcu_variant,
        "param_rounding": round_params, "code": code, "sources_sha256": code["sources_sha256"],
        "complete": False,
    }


def prepare_out(out: Path, manifest: dict, resume: bool, force: bool) -> None:
    """Make `out` ready: new, or resumed (same manifest), or replaced (`force`, a sweep's only)."""
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: exists and is not a folder")
    have = out / MANIFEST
    if out.is_dir() and any(out.iterdir()):
        if resume:
            if not have.is_file():
                raise SweepError(f"--resume: {out} holds no {MANIFEST}: not a sweep's folder")
            old = json.loads(have.read_text())
            for k in _MATCH:
                if old.get(k) != manifest[k]:
                    why = {"sources_sha256": "the code changed since", "campaign_sha256": "the campaign file changed since",
                           "tcu_variant": "its rows are another TCU's",
                           "param_rounding": "its rows are another TCU's"}
                    raise SweepError(f"--resume: {out} was made with another {k} ({old.get(k)!r}, now {manifest[k]!r}): "
                                     f"{why.get(k, 'the chunks would not match')}; use a new --out or --force")
            return
        if not force:
            raise SweepError(f"{out}: folder exists and is not empty (use --resume to continue it or --force to replace it)")
        if not have.is_file():
            raise SweepError(f"{out}: folder exists and does not hold a sweep (no {MANIFEST}); not replacing it")
        shutil.rmtree(out)
    elif resume:
        raise SweepError(f"--resume: {out} does not exist or is empty: nothing to resume")
    (out / CHUNK_DIR).mkdir(parents=True, exist_ok=True)
    write_json_whole(have, manifest)


def check_design(campaign, columns: dict, tcu_variant: str = DEFAULT_VARIANT, round_params: str | None = None) -> None:
    """Every variant's records through the blocks' cross-checks, vectorised, before any run;
    for the fixed-point TCU (or parameters rounded onto its grid) also every parameter, derived
    ones included, against its format."""
    fixed = tcu_variant not in FLOAT_TYPES or round_params == "fixed"
    for b, base in enumerate(campaign.bases):
        template = Template.of(base)
        for s in range(0, campaign.variants, CHECK_BLOCK):
            e = min(s + CHECK_BLOCK, campaign.variants)
            part = {k: v[s:e] for k, v in columns.items()}
            batch = VariantBatch.of(template, part, np.zeros(e - s, np.int64) + 1)
            where = f"{Path(campaign.source).name}: base '{base.name}': "

            def label(i, s=s):
                return "variant " + str(s + i) + ": " + ", ".join(f"{k} = {columns[k][s + i]}" for k in columns)
            try:
                batch.check(where, label)
                if fixed:
                    check_fits_all(tcu_params_of(batch), where, label)
            except ParamError as e_:
                raise SweepError(str(e_)) from None


def _write_chunk(out: Path, chunk: Chunk, table) -> None:
    import pyarrow.parquet as pq

    write_whole(out / CHUNK_DIR / f"{chunk.name}.parquet", lambda tmp: pq.write_table(table, tmp))


def _done_chunks(out: Path, chunks: list[Chunk]) -> set[Chunk]:
    names = {p.stem for p in (out / CHUNK_DIR).glob("*.parquet")}
    return {c for c in chunks if c.name in names}


def collect(out: Path, campaign, chunks: list[Chunk]):
    """Every chunk's rows in one table, ordered by variant, base and shift."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(out / CHUNK_DIR / f"{c.name}.parquet") for c in chunks]
    table = pa.concat_tables(tables)
    order = {b.name: i for i, b in enumerate(campaign.bases)}
    base_order = pa.array([order[x] for x in table.column("base").to_pylist()], pa.int64())
    table = table.append_column("_base_order", base_order)
    table = table.sort_by([("variant", "ascending"), ("_base_order", "ascending"), ("shift", "ascending")])
    return table.drop_columns(["_base_order"])


def run_sweep(campaign, out: str | Path, *, engine: str = "local", jobs: int | None = None, scheduler: str | None = None,
              resume: bool = False, force: bool = False, chunk_size: int = DEFAULT_CHUNK, progress: bool | None = None,
              reports: bool = True, tcu_variant: str = DEFAULT_VARIANT, round_params: str | None = None) -> SweepOutcome:
    """Run `campaign` into `out` (see the module docstring), the TCU in the number format
    `tcu_variant` (controller.variants), its parameters rounded into `round_params`'s storage if
    given (the float64 TCU only: a conditioning floor for `amt-hil backtoback --floor`); returns
    what was done."""
    import pyarrow.parquet as pq

    out = Path(out)
    if not 1 <= chunk_size <= 100_000:
        raise SweepError(f"--chunk {chunk_size}: allowed 1..100000 variants")
    jobs = default_jobs() if jobs is None else jobs
    if not 1 <= jobs <= 512:
        raise SweepError(f"--jobs {jobs}: allowed 1..512")
    check_engine(engine, scheduler)
    check_variant(tcu_variant, "--tcu: ")
    if round_params is not None:
        check_rounding(round_params, tcu_variant, "--round-params: ")
    if reports and campaign.worst_mf4:
        from hil.can.recorder import require_asammdf

        require_asammdf(f"{campaign.source}: report.mf4")
    chunks = plan_chunks(campaign, chunk_size)
    columns = design_columns(campaign)
    check_design(campaign, columns, tcu_variant, round_params)
    prepare_out(out, _manifest(campaign, chunk_size, len(chunks), tcu_variant, round_params), resume, force)
    todo = [c for c in chunks if c not in _done_chunks(out, chunks)]

    first = {k: v[:1] for k, v in columns.items()}
    seed0 = noise_seeds(campaign.seed, 0, 1)
    from hil.campaigns.worker import warm_up

    warm_up(campaign, first, seed0, tcu_variant, round_params)  # compile here, once, before any worker reads the cache

    def task(c: Chunk):
        return c, {k: v[c.start:c.stop] for k, v in columns.items()}, noise_seeds(campaign.seed, c.start, c.stop)

    from tqdm import tqdm

    total = sum(c.stop - c.start for c in chunks)
    bar = tqdm(total=total, initial=total - sum(c.stop - c.start for c in todo), unit="variant", dynamic_ncols=True,
               disable=(not sys.stderr.isatty()) if progress is None else not progress, desc=campaign.name)
    # the local engine's workers run the chunks and then the reports (their worst cases and
    # plots), up and warm by then; the reports of a Dask sweep, or of more workers than cores,
    # get local workers of their own once the sweep's are gone
    from hil.campaigns.report import write_reports

    report_jobs = min(jobs, default_jobs())
    reuse = engine == "local" and jobs <= report_jobs
    workers = (local_workers(campaign, jobs, first, seed0, TcuChoice(tcu_variant, round_params))
               if engine == "local" else nullcontext())
    with workers as pool:
        t0 = time.perf_counter()
        n_run = 0
        done_at = []
        try:
            for chunk, table in run_engine(engine, campaign, (task(c) for c in todo), jobs, first, seed0, scheduler,
                                           TcuChoice(tcu_variant, round_params), pool):
                _write_chunk(out, chunk, table)
                n_run += 1
                done_at.append((time.perf_counter() - t0, chunk.stop - chunk.start))
                bar.update(chunk.stop - chunk.start)
        except KeyboardInterrupt:
            bar.close()
            kept = len(_done_chunks(out, chunks))
            print(f"amt-hil sweep: interrupted: {kept} of {len(chunks)} chunks kept in {out / CHUNK_DIR}; "
                  f"rerun with --resume to finish", file=sys.stderr)
            raise
        bar.close()
        wall = time.perf_counter() - t0
        table = collect(out, campaign, chunks)
        write_whole(out / RESULTS, lambda tmp: pq.write_table(table, tmp))
        ran = sum(c.stop - c.start for c in todo)
        outcome = SweepOutcome(out, len(chunks), n_run, wall, ran / wall if ran and wall > 0 else None, table, done_at)
        if reports and reuse:
            write_reports(campaign, out, table, outcome, tcu_variant, round_params, jobs=report_jobs, pool=pool)
    if reports and not reuse:
        # the worst cases on this machine's processes whatever the engine: they write into DIR
        write_reports(campaign, out, table, outcome, tcu_variant, round_params, jobs=report_jobs)
    manifest = json.loads((out / MANIFEST).read_text())
    manifest.update(complete=True, engine=engine, jobs=jobs, wall_s=round(wall, 3))
    write_json_whole(out / MANIFEST, manifest)
    return outcome
