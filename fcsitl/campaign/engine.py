"""The campaign engine: plan, chunks of flights as tasks, Parquet results, resume, Dask (shell).

Folder of a campaign (``--out``)::

    campaign.json                 the resolved campaign (spec, controllers' sha256, parameters)
    controllers/<name>/*.json     the coefficient files flown (copied: the folder is self-contained)
    plan.parquet                  every planned flight: id, vertex?, seed, unit coordinates, values
    results/<name>/chunk-NNNNNN.parquet   one file per finished chunk (written to a temporary
                                  name, then renamed: a file there is complete)
    search/<name>/<requirement>.json      worst-case searches
    replays/<name>/<requirement>/         SITL run folders of the worst cases
    figures/*.png, summary.json

A chunk's flights and their results depend only on the campaign (never on which worker ran it,
or when), so an interrupted campaign finished by ``--resume`` equals an uninterrupted one, file
for file. Without ``--workers`` / ``--scheduler`` everything runs in this process; with them a
``dask.distributed`` client sends chunks as tasks and writes results as they finish
(``as_completed``); a chunk lost with its worker is sent again.

For tests of the interruption itself, ``FCSITL_CAMPAIGN_PAUSE_AFTER_CHUNKS=N`` (a positive
integer; anything else is ignored) makes the run wait for a signal after it has written its
N-th chunk, so that a Ctrl-C (SIGINT) or SIGTERM lands at a known point instead of a race with
the chunks still running.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import numpy as np

from firmware_model import coeffs as schema
from firmware_model.axes import AXES

from .. import inputs
from ..requirements import scenario_windows
from .files import chunk_path, read_results, write_json, write_parquet
from .flights import FlightBuilder
from .params import CampaignError, Param, values_of
from .progress import Progress
from .spec import CampaignSpec, check_vertices
from .tasks import Context, fly_chunk, run_chunk

SCHEMA = "fcsitl.campaign"
SCHEMA_VERSION = 1


# --------------------------------------------------------------------------- plan (pure)
@dataclass
class Plan:
    """Every flight of a campaign (the same points for every controller pair).

    ``unit`` (M, P) in [0, 1]: the box's 2^P vertices first, then the sampled points; ``lo``,
    ``hi`` (P,) the ranges; ``vertex`` (M,); ``seeds`` (M,) noise seeds. The parameter values are
    ``lo + (hi - lo) unit`` (:meth:`values`, computed per chunk: the plan holds one array per flight).
    """

    unit: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    vertex: np.ndarray
    seeds: np.ndarray
    integer: np.ndarray | None = None  #: (P,) whole-number parameters (:func:`.params.values_of`)

    @property
    def n(self) -> int:
        return int(self.seeds.shape[0])

    def values(self, a: int = 0, b: int | None = None) -> np.ndarray:
        """Parameter values of flights ``a:b``, shape (b - a, P)."""
        u = self.unit[a:b]
        integer = np.zeros(self.lo.shape, bool) if self.integer is None else self.integer
        return values_of(self.lo, self.hi, integer, u) if u.shape[1] else u


def make_plan(params: list[Param], flights: int, sampling: str, seed: int) -> Plan:
    """The campaign's flights: vertices of the parameter box plus ``flights`` quasi-random points."""
    from scipy.stats import qmc

    P = len(params)
    check_vertices(params)
    if P:
        vert = np.array(list(product((0.0, 1.0), repeat=P)), float)
        if flights:
            rng = np.random.default_rng(seed)
            eng = qmc.Sobol(P, scramble=True, rng=rng) if sampling == "sobol" else qmc.LatinHypercube(P, rng=rng)
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # Sobol balance: any n is fine here
                samp = eng.random(flights)
        else:
            samp = np.zeros((0, P))
        unit = np.concatenate([vert, samp])
    else:
        vert = np.zeros((0, 0))
        unit = np.zeros((max(flights, 1), 0))
    lo = np.array([p.lo for p in params])
    hi = np.array([p.hi for p in params])
    vertex = np.zeros(unit.shape[0], bool)
    vertex[: vert.shape[0]] = True
    seeds = np.random.SeedSequence(seed).generate_state(unit.shape[0], dtype=np.uint32).astype(np.int64)
    integer = np.array([p.integer for p in params], bool)
    return Plan(unit=unit, lo=lo, hi=hi, vertex=vertex, seeds=seeds, integer=integer)


def chunks_of(n: int, size: int) -> list[tuple[int, int]]:
    """[start, stop) of each chunk of ``size`` flights."""
    return [(a, min(n, a + size)) for a in range(0, n, size)]


# --------------------------------------------------------------------------- controllers
def designed_files(method: str, af, say, out: Path) -> dict[str, Path]:
    """The method's pair for the airframe, designed once: the design cache's own files
    (:func:`fcsitl.design.cache.cached_design`, ``<cache>/designs/<key>/``, keyed by the airframe's
    content, the method, axis and loop rate and the design code's fingerprint: a pair designed by
    other code is never flown; the same files ``fcsitl sitl`` uses). With the cache turned off
    (``FCSITL_CACHE_DIR=""``) the pair is designed into ``out/designed``."""
    from ..design.cache import cached_design, default_coefficient_files

    rate = float(af.loop_rate_hz)
    files = {a: cached_design(af, method, a, rate, say) for a in AXES}
    if all(f is not None for f in files.values()):
        return {a: f for a, f in files.items() if f is not None}
    return default_coefficient_files(out / "designed", airframe=af, method=method, progress=say)


def resolve_controllers(spec: CampaignSpec, af, out: Path, say) -> dict[str, dict[str, Path]]:
    """name -> {axis: file}, copied under ``out/controllers/<name>/``."""
    res = {}
    for name, v in spec.controllers.items():
        if isinstance(v, str):
            files = designed_files(v, af, say, out)
        else:
            files = {}
            assert isinstance(v, list)
            for f in v:
                p = Path(spec._path(f))
                try:
                    c = schema.load(p)
                except schema.CoefficientFileError as e:
                    raise CampaignError(f"controllers.{name}: {e}") from None
                if c.axis in files:
                    raise CampaignError(f"controllers.{name}: two files for axis {c.axis} ({files[c.axis]}, {p})")
                if not schema.rates_match(c.sample_rate_hz, af.loop_rate_hz):
                    raise CampaignError(
                        f"controllers.{name}: {p} is discretized at {c.sample_rate_hz:g} Hz, "
                        f"the airframe's loop rate is {af.loop_rate_hz:g} Hz"
                    )
                files[c.axis] = p
            missing = [a for a in AXES if a not in files]
            if missing:
                raise CampaignError(f"controllers.{name}: no controller for axis {', '.join(missing)} (give both)")
        res[name] = files
    return res


def copy_controllers(files: dict[str, dict[str, Path]], out: Path) -> dict[str, dict[str, Path]]:
    copied: dict[str, dict[str, Path]] = {}
    for name, fs in files.items():
        d = out / "controllers" / name
        d.mkdir(parents=True, exist_ok=True)
        copied[name] = {}
        for a, f in fs.items():
            dst = d / f"{a}.json"
            if not dst.exists() or dst.read_bytes() != Path(f).read_bytes():
                tmp = dst.with_name(dst.name + ".tmp")
                shutil.copyfile(f, tmp)
                os.replace(tmp, dst)
            copied[name][a] = dst
    return copied


# --------------------------------------------------------------------------- progress
# --------------------------------------------------------------------------- executors
class InProcess:
    """Runs chunks one after the other in this process."""

    name = "in-process"

    def run(self, contexts: dict, tasks: list):
        for t in tasks:
            name, cid, ids, V, seeds = t
            yield t, run_chunk(contexts[name], ids, V, seeds)

    def map(self, ctx: Context, parts: list):
        return [run_chunk(ctx, *p) for p in parts]

    def close(self) -> None:
        pass


class DaskExecutor:
    """Chunks as Dask tasks on a ``LocalCluster`` (``workers``) or an existing scheduler."""

    def __init__(
        self,
        workers: int | None = None,
        scheduler: str | None = None,
        say=print,
        connect_timeout_s: float = 5.0,
    ):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise CampaignError(
                "--workers / --scheduler need dask.distributed: pip install 'fcsitl[cluster]'"
            ) from None
        import logging

        self.cluster = None
        self.say = say
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=f"{connect_timeout_s}s")
            except (OSError, TimeoutError) as e:
                raise CampaignError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
            self.name = f"dask scheduler {scheduler}"
        else:
            self.cluster = LocalCluster(
                n_workers=int(workers or 1),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = Client(self.cluster)
            self.name = f"dask LocalCluster, {workers} workers"
        self._ctx: dict = {}

    def _scattered(self, contexts: dict):
        for name, ctx in contexts.items():
            if name not in self._ctx:
                self._ctx[name] = self.client.scatter(ctx, broadcast=True)
        return self._ctx

    def run(self, contexts: dict, tasks: list):
        from dask.distributed import as_completed

        ctxf = self._scattered(contexts)
        futs = {}
        for t in tasks:
            name, cid, ids, V, seeds = t
            f = self.client.submit(run_chunk, ctxf[name], ids, V, seeds, key=f"chunk-{name}-{cid}-0", pure=False)
            futs[f] = (t, 0)
        ac = as_completed(list(futs))
        for f in ac:
            t, tries = futs.pop(f)
            try:
                res = f.result()
            except Exception as e:  # noqa: BLE001 - a worker died (KilledWorker) or the task failed
                if tries >= 3:
                    raise CampaignError(f"chunk {t[1]} of {t[0]} failed {tries + 1} times: {e}") from None
                self.say(f"chunk {t[1]} of {t[0]} lost ({type(e).__name__}); running it again")
                name, cid, ids, V, seeds = t
                g = self.client.submit(
                    run_chunk, ctxf[name], ids, V, seeds, key=f"chunk-{name}-{cid}-{tries + 1}", pure=False
                )
                futs[g] = (t, tries + 1)
                ac.add(g)
                continue
            yield t, res

    def map(self, ctx: Context, parts: list):
        f = self._scattered({ctx.name: ctx})[ctx.name]
        futs = [self.client.submit(run_chunk, f, *p, pure=False) for p in parts]
        return self.client.gather(futs)

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


# --------------------------------------------------------------------------- the campaign
class Campaign:
    """One campaign run: prepare -> sample -> search -> replay -> report.

    Parameters
    ----------
    spec : the campaign (None with ``resume``: read from ``out/campaign.json``).
    out : the campaign folder.
    workers, scheduler : Dask scale-out (neither: in-process).
    connect_timeout_s : how long to keep trying to reach ``scheduler`` [s] (Dask retries a
        refused connection until then: a scheduler that is still starting is waited for).
    progress : status lines on stderr.
    """

    def __init__(
        self,
        spec: CampaignSpec | None,
        out: Path,
        *,
        workers=None,
        scheduler=None,
        connect_timeout_s=5.0,
        progress=True,
        resume=False,
        log=None,
    ):
        self.out = Path(out)
        self.log = log or sys.stderr
        self.progress = progress
        self.resume = resume
        self.workers, self.scheduler = workers, scheduler
        self.connect_timeout_s = float(connect_timeout_s)
        if resume:
            doc = self._read_state()
            saved = CampaignSpec.from_dict(doc["spec"])
            if spec is not None and spec.digest() != saved.digest():
                raise CampaignError(
                    f"--resume {self.out}: the campaign there differs from the one given; resume it without a file"
                )
            spec = saved
        if spec is None:
            raise CampaignError("no campaign given")
        self.spec = spec

    def say(self, msg: str) -> None:
        if self.progress:
            print(f"campaign: {msg}", file=self.log, flush=True)

    def _read_state(self) -> dict:
        p = self.out / "campaign.json"
        if not p.exists():
            raise CampaignError(f"--resume {self.out}: no campaign there (no campaign.json)")
        try:
            doc = inputs.read_json(p, what="campaign state", error=CampaignError)
        except CampaignError as e:
            raise CampaignError(f"--resume {self.out}: {e}") from None
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise CampaignError(f"--resume {self.out}: campaign.json is not a campaign ({inputs.short(doc)[:60]})")
        return doc

    # -- prepare --------------------------------------------------------------------------
    def prepare(self) -> None:
        """Validate everything, design/copy the controllers, write campaign.json and plan.parquet."""
        spec = self.spec
        af, scn, params, reqs = spec.load()
        self.af, self.scn, self.params, self.reqs = af, scn, params, reqs
        self.rate = af.loop_rate_hz
        fb = FlightBuilder(af, scn, params, self.rate)
        self.fb = fb
        windows = scenario_windows(scn)
        from ..requirements import applicable

        if spec.requirements_tbl:
            for r in reqs:
                user = r.name in spec.requirements_tbl or any(
                    isinstance(spec.requirements_tbl.get(a), dict) and r.name in spec.requirements_tbl[a] for a in AXES
                )
                if user and not applicable(r, windows):
                    raise CampaignError(
                        f"requirements.{r.name}: the scenario measures no {r.metric} (no event to measure it on)"
                    )
        self.plan = make_plan(params, spec.flights, spec.sampling, spec.seed)
        self.assess_feasibility()
        if self.resume:  # the files flown so far, copied into the folder when it started
            saved = self._read_state()["controllers"]
            self._files = {n: {a: self.out / "controllers" / n / f"{a}.json" for a in fs} for n, fs in saved.items()}
            for name, fs in self._files.items():
                for a, f in fs.items():
                    try:
                        sha = schema.load(f).sha256
                    except schema.CoefficientFileError as e:
                        raise CampaignError(f"--resume {self.out}: {e}") from None
                    if saved[name][a]["sha256"] != sha:
                        raise CampaignError(f"--resume {self.out}: {f} changed since the campaign started")
        else:
            self._files = resolve_controllers(spec, af, self.out, self.say)

    def assess_feasibility(self) -> None:
        """The controller-independent floors over the plan (:mod:`.feasibility`): ``floors``, and
        ``infeasible``: requirement -> (N,) bool, the flights where no controller can meet it."""
        from .feasibility import assess, infeasible_flights

        V = self.plan.values()
        self.floors = assess(self.params, self.reqs, self.scn, self.af, V=V)
        self.infeasible = infeasible_flights(self.floors, self.params, V, self.scn, self.af)
        for f in self.floors:
            if f.infeasible and f.rigorous:
                self.say(f.line())

    def write_state(self) -> None:
        """Copy the controllers, write campaign.json and plan.parquet (a new campaign)."""
        spec, params = self.spec, self.params
        self.out.mkdir(parents=True, exist_ok=True)
        for stale in self.out.glob("results/*/*.tmp-*"):
            stale.unlink()  # a chunk being written when the run was interrupted
        self.files = copy_controllers(self._files, self.out) if not self.resume else self._files
        self.contexts = {}
        for name, fs in self.files.items():
            ctrl = {a: schema.load(f) for a, f in fs.items()}
            self.contexts[name] = Context(name, self.fb, ctrl, self.reqs, self.rate)
        state = {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "spec": spec.as_dict(),
            "controllers": {
                n: {a: {"file": str(f), "sha256": schema.load(f).sha256} for a, f in fs.items()}
                for n, fs in self.files.items()
            },
            "parameters": [{"name": p.name, "lo": p.lo, "hi": p.hi, "unit": p.unit} for p in params],
            "flights_per_controller": self.plan.n,
            "vertices": int(self.plan.vertex.sum()),
            "chunk": spec.chunk,
        }
        if not self.resume:
            write_json(state, self.out / "campaign.json")
            self._write_plan()

    def _write_plan(self) -> None:
        """plan.parquet, one row group per chunk (memory: one chunk)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        plan, path = self.plan, self.out / "plan.parquet"
        tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
        writer = None
        try:
            for a, b in chunks_of(plan.n, self.spec.chunk):
                V = plan.values(a, b)
                cols = {"flight": np.arange(a, b), "vertex": plan.vertex[a:b], "seed": plan.seeds[a:b]}
                for j, p in enumerate(self.params):
                    cols[f"u.{p.name}"] = plan.unit[a:b, j]
                    cols[p.name] = V[:, j]
                t = pa.table(cols)
                if writer is None:
                    writer = pq.ParquetWriter(tmp, t.schema)
                writer.write_table(t)
        finally:
            if writer is not None:
                writer.close()
        os.replace(tmp, path)

    # -- sample ---------------------------------------------------------------------------
    def executor(self):
        if self.workers or self.scheduler:
            return DaskExecutor(self.workers, self.scheduler, self.say, self.connect_timeout_s)
        return InProcess()

    def sample(self, ex) -> None:
        plan = self.plan
        chunks = chunks_of(plan.n, self.spec.chunk)
        tasks, done = [], 0
        for name in self.contexts:
            for cid, (a, b) in enumerate(chunks):
                if chunk_path(self.out, name, cid).exists():
                    done += b - a
                    continue
                ids = np.arange(a, b)
                tasks.append((name, cid, ids, plan.values(a, b), plan.seeds[a:b]))
        total = plan.n * len(self.contexts)
        pr = Progress(total, self.log, self.progress)  # the flying phase: "flights" says it
        if done:
            self.say(f"resuming: {done} of {total} flights already done")
            pr.add(done, already=True)
        if not tasks:
            return
        self.say(f"{len(tasks)} chunks of <= {self.spec.chunk} flights, {ex.name}")
        pause_after = _pause_after_chunks()
        for written, (t, cols) in enumerate(ex.run(self.contexts, tasks), start=1):
            name, cid = t[0], t[1]
            write_parquet(cols, chunk_path(self.out, name, cid))
            pr.add(len(t[2]))
            while written == pause_after:  # until a signal: its handler raises KeyboardInterrupt here
                time.sleep(0.5)  # (a sleep loop, not signal.pause(): a signal just before it is not lost)

    # -- run ------------------------------------------------------------------------------
    def run(self) -> dict:
        """The whole campaign; returns the summary (also written to ``summary.json``)."""
        t0 = time.perf_counter()
        self.prepare()  # validates everything; writes nothing
        ex = self.executor()  # an unreachable scheduler fails here, before anything is written
        old = signal.getsignal(signal.SIGTERM)
        try:
            self.write_state()
            if threading_main():
                signal.signal(signal.SIGTERM, _sigterm)
            self.say(
                f"{self.spec.name}: {len(self.contexts)} controller pair(s) x {self.plan.n} flights "
                f"({int(self.plan.vertex.sum())} vertices), {len(self.params)} parameters -> {self.out}"
            )
            from .verdicts import growth_resolution_note

            warning = growth_resolution_note(self.scn)["warning"]
            if warning:  # once, even with -q: the verdicts it limits are in summary.json
                print(f"campaign: warning: {warning}", file=self.log, flush=True)
            t_s = time.perf_counter()
            self.sample(ex)
            timing = {"sampling_s": time.perf_counter() - t_s}
            from .report import finish

            summary = finish(self, ex, timing)
        finally:
            if threading_main():
                signal.signal(signal.SIGTERM, old)
            ex.close()
        summary["timing"]["total_s"] = time.perf_counter() - t0
        write_json(summary, self.out / "summary.json")
        return summary


def _pause_after_chunks() -> int | None:
    """``FCSITL_CAMPAIGN_PAUSE_AFTER_CHUNKS`` (module docstring), or None."""
    try:
        n = int(os.environ.get("FCSITL_CAMPAIGN_PAUSE_AFTER_CHUNKS", ""))
    except ValueError:
        return None
    return n if n > 0 else None


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _sigterm(signum, frame):
    raise KeyboardInterrupt


__all__ = ["Campaign", "Context", "Plan", "chunks_of", "fly_chunk", "make_plan", "read_results", "run_chunk"]
