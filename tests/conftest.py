"""Fixtures shared by the test modules (pytest loads this file before them).

Helper *functions* shared by several modules live in helper modules beside the tests
(``sitl_helpers.py``: the SITL runner and process checks; ``export_samples.py``: hand-made
coefficient documents; ``shared_results.py``: results computed once per run across xdist
workers). A few test modules import the helpers of the module they extend (test_campaign's
campaign files and fixture for test_campaign_cluster, _integer and _mu; test_interrupt_sitl's run
checks for test_interrupt_early; test_startup_imports' module lists for test_rotor_plant).
"""

import os
import sys
from pathlib import Path

import pytest
from shared_results import run_root, shared_result

from fcsitl.airframe import load_airframe

#: modules whose tests take longest, started first so that the workers finish together (order only;
#: pyproject.toml passes --no-loadscope-reorder, else pytest-xdist would start the modules with the
#: most tests first and leave a long module of few tests, such as a D-K iteration, for the end).
#: Measured test time per module, largest first (2026-12-15 16:26, --durations=0 on 3 workers).
LONGEST_FIRST = (
    "test_musyn_pitch.py",  # computes the shared pitch D-K (test_export_c reads it later)
    "test_musyn.py",  # the roll D-K, on another worker meanwhile
    "test_firmware_link.py",  # mostly waits (time-outs, telemetry windows): early, beside the CPU work
    "test_mavsdk_verdicts.py",  # 10 SITL flights, 5 of them in real time (mostly waiting)
    "test_mavsdk.py",  # 2 SITL flights and 2 firmware runs with MAVSDK attached
    "test_interrupt_sitl.py",  # 20 interrupted SITL runs
    "test_cli_design.py",
    "test_coupled.py",
    "test_asflown.py",
    "test_campaign.py",
    "test_verdict_sitl.py",
    "test_sitl_e2e.py",
    "test_rotor_batch.py",
    "test_campaign_cluster.py",
    "test_sitl_files.py",
    "test_security.py",
    "test_reproduce.py",
    "test_reduce.py",
    "test_rotor_sitl.py",
    "test_campaign_mu.py",
    "test_batch_flight.py",
    "test_export_c.py",  # after test_musyn_pitch: the pitch D-K is computed by then
    "test_batch_sitl.py",
    "test_musyn_default.py",
    "test_can_sitl.py",
    "test_signing_sitl.py",
    "test_plant_link.py",
    "test_mu_analysis.py",
    "test_flood.py",
    "test_signing.py",
    "test_di.py",
    "test_mu_bounds.py",
    "test_rotor_plant.py",
    "test_startup_imports.py",
)


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (pyproject.toml): for the whole suite one worker more than the available cores,
    for a run selected by marker (``-m "not slow"``, the quick subset) one per core; a run of one
    named test file (or test ids of one file) stays in this process: with ``--dist loadscope`` a
    module runs on one worker anyway, and starting the workers would only cost time.

    Why one more: the slow tests wait for a while (link-loss and heartbeat time-outs of the
    firmware, Dask's start-up, child processes exchanging datagrams) and leave their core idle
    meanwhile; a third worker on 2 cores fills it (2026-12-15, the same checkout back to back at
    load ~1: the full suite 125.6 s with 3 workers, 135.0 s with 2, 126.6 s with 4). The quick
    subset does not wait: there a third worker only adds its start-up (19.3 / 18.8 s with 3,
    18.2 / 18.3 s with 2)."""
    files = {a.split("::")[0] for a in config.args}
    if config.args_source == pytest.Config.ArgsSource.ARGS and len(files) == 1 and next(iter(files)).endswith(".py"):
        return 0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if cores < 2:
        return 0
    return cores if config.option.markexpr else cores + 1


def pytest_collection_modifyitems(config, items):
    """Longest modules first (:data:`LONGEST_FIRST`), the rest in their usual order."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))


@pytest.fixture(scope="session")
def af():
    """The shipped Joker 3 airframe (immutable: one load for the whole session)."""
    return load_airframe()


@pytest.fixture(scope="session", autouse=True)
def design_cache(tmp_path_factory):
    """One design cache for the whole run (``$FCSITL_CACHE_DIR``, inherited by every process a test
    starts): the default controllers are designed once per run, never read from the user's cache.
    Under pytest-xdist the workers share it (entries are written atomically)."""
    path = run_root(tmp_path_factory) / "design-cache"
    old = os.environ.get("FCSITL_CACHE_DIR")
    os.environ["FCSITL_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("FCSITL_CACHE_DIR", None)
    else:
        os.environ["FCSITL_CACHE_DIR"] = old


def seed_bytecode_cache(prefix: Path) -> int:
    """Hard-link into ``prefix`` the bytecode files this process imported its modules from.

    With ``PYTHONPYCACHEPREFIX`` Python reads bytecode only from the prefix (a module's file
    ``prefix/<source's folder>/<name>.cpython-XY.pyc``), so the first processes of a run compiled
    NumPy, SciPy, python-control, matplotlib and the MAVLink dialect from source again (2.4 s of
    CPU for their imports), although their own ``__pycache__`` files are there; several processes
    starting at once each did. The modules this worker has imported (the test modules' imports)
    are linked in from those files (the same bytes; Python checks them against the source as
    usual); the project's own modules have no bytecode file and are compiled into the prefix on
    first use. Returns the number of files linked (0 where the prefix is on another file system).
    """
    n = 0
    for m in list(sys.modules.values()):
        src, cached = getattr(m, "__file__", None), getattr(m, "__cached__", None)
        if not src or not cached or "__pycache__" not in cached or not os.path.exists(cached):
            continue
        folder = os.path.dirname(os.path.abspath(src))
        dst = prefix / folder.lstrip(os.sep) / os.path.basename(cached)
        try:
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.link(cached, dst)
            n += 1
        except FileExistsError:  # another worker linked it
            pass
        except OSError:  # another file system: they are compiled on first use instead
            return n
    return n


@pytest.fixture(scope="session", autouse=True)
def bytecode_cache(tmp_path_factory):
    """One bytecode cache for the Python processes the tests start (``PYTHONPYCACHEPREFIX``, a
    folder of this run shared by the workers; bytecode written there even when the environment
    says ``PYTHONDONTWRITEBYTECODE``, and nowhere else: not into the checkout).

    The suite starts several hundred interpreters (each SITL flight three: orchestrator, firmware,
    plant; the CLI tests one each). Without a cache each of them compiled the project's modules
    from source again (about 0.05 s of CPU per process, 0.15 s per flight); with it only the
    first process that imports a module compiles it. Compiled code is the same code: Python
    checks each cached file against its source's size and time stamp and recompiles a stale one.
    The test workers themselves are unaffected (started before this fixture). A process started
    under a file-size limit must not write into the cache (``test_sitl_files.run_limited``): a
    bytecode file cut short at the limit is renamed into place like a complete one."""
    names = ("PYTHONPYCACHEPREFIX", "PYTHONDONTWRITEBYTECODE")
    old = {k: os.environ.get(k) for k in names}
    prefix = run_root(tmp_path_factory) / "pycache"
    seed_bytecode_cache(prefix)
    os.environ["PYTHONPYCACHEPREFIX"] = str(prefix)
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def mu_pitch_dk(tmp_path_factory):
    """``(K, info)`` of what ``fcsitl design --method mu --axis pitch`` runs: the quick profile's
    D-K iteration and µ-K polish (``dk_iteration(P, **design_options())``); computed once per test
    run for the µ tests (tests/test_musyn_pitch.py, tests/test_musyn_default.py) and the export of
    µ controllers (2-5 s; the thorough profile took 10-22 s here, and its D-K alone is tested by
    tests/test_musyn_pitch.py)."""

    def compute():
        from fcsitl.design.musyn import design_options, dk_iteration
        from fcsitl.models.generalized import generalized_plant

        return dk_iteration(generalized_plant(load_airframe().axis("pitch")), **design_options())

    return shared_result(tmp_path_factory, "mu_pitch_dk", compute)


@pytest.fixture(scope="session")
def mu_pitch_doc(mu_pitch_dk, af):
    """The coefficient document of :func:`mu_pitch_dk`'s controller, as ``fcsitl design --method mu``
    writes it (:func:`fcsitl.design.pipeline.to_document` with the same arguments; the design
    figures aside, the same document)."""
    from fcsitl.design.pipeline import to_document

    K, _ = mu_pitch_dk
    return to_document("mu", af.axis("pitch"), K, airframe=af, rate_hz=af.loop_rate_hz)


# ---------------------------------------------------------------------------------------------
# a test writes only under its temporary folder: the checkout is the same after the run (issue 26;
# runs/ is git-ignored, so `git status` alone would not show a run folder left there)
_CHECKOUT = Path(__file__).resolve().parent.parent
_TOOL_DIRS = {".pytest_cache", "__pycache__", ".mypy_cache", ".ruff_cache", ".hypothesis", ".git"}


def _checkout_entries() -> set[str]:
    """The checkout's top-level entries and those of the folders commands write to by default."""
    out = set()
    for p in _CHECKOUT.iterdir():
        if p.name in _TOOL_DIRS or p.name.endswith(".egg-info"):
            continue
        out.add(p.name)
        if p.name in ("runs", "reproduce") and p.is_dir():
            out.update(f"{p.name}/{q.name}" for q in p.iterdir())
    return out


def pytest_sessionstart(session):
    session.config._fcsitl_checkout = _checkout_entries()  # noqa: SLF001 - read at the end


def pytest_sessionfinish(session, exitstatus):
    if hasattr(session.config, "workerinput"):  # an xdist worker: the controller checks once
        return
    before = getattr(session.config, "_fcsitl_checkout", None)
    if before is None:
        return
    new = sorted(_checkout_entries() - before)
    if new:
        print(f"\nERROR: the tests left files in the checkout {_CHECKOUT}: {', '.join(new)}", file=sys.stderr)
        session.exitstatus = 1
