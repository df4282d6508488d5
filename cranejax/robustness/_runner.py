"""The batched, resumable study runner.

Layout of an output folder::

    DIR/config.toml          the study config as given (a copy)
    DIR/plan.json            fingerprint, batch size, groups: what --resume checks
    DIR/scenarios.npz        the scenario set (reload with ScenarioSet.load)
    DIR/scenarios.csv        the same, human readable (one row per scenario)
    DIR/batches/CTRL/gG-bBBBB.npz   per-batch results, each written atomically
    DIR/metrics.csv          per-scenario metrics, all controllers
    DIR/summary.json         success rates, percentiles, failures per controller
    DIR/*.png                figures (swing envelopes, CDFs, heat maps)

Scenarios are grouped by what must be equal within one ``simulate`` call
(friction on/off, control period).  Each group is cut into batches of one
size (the last one padded with copies of its last row, whose results are
dropped), so each group compiles once per controller structure
(``simulate`` may compile a second variant for a batch that needs none of
its optional features: knocks, quantisation, saturation).  Controllers of
one law share a structure (other gains are other numbers); with
``run.share_programs = true`` (off by default) controllers of different
laws share one too, each run as a ``cranejax.control.switch.LawSwitch`` of
one controller per structure with its own acting (each batch then also
computes the other laws; the results are the same but for the last bits of
some inputs recorded at the end, see ``LawSwitch``), so each group compiles
one rollout program.  A
batch file is written only once its batch is finished, with a rename, so a
run killed at any moment leaves only complete batch files; ``resume=True``
skips them and runs the rest, then rebuilds the CSV, summary and figures from
all batch files — the same bytes an uninterrupted run writes.

Several processes (``jax.distributed``, ``cranejax.common.devices``) share
one study folder (a shared filesystem): process 0 prepares it (or checks it
on ``--resume``) while the others wait, then every process takes unfinished
batches one at a time by creating ``DIR/batches/CTRL/gG-bBBBBB.claim``
exclusively (process p starts its search p/N of the way down the list, so
that each mostly compiles its own groups), and process 0, its own work done,
waits for every batch file (bounded: it gives up after ``wait_bound`` seconds
without a new one) and assembles the results.  A killed process leaves
complete batch files and a stale claim; ``--resume`` (all processes
relaunched) clears the claims and runs what is missing.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
import time

import numpy as np

from ..common import jsonio
from ..common.config import ConfigError
from ..common.io import atomic_write_bytes, check_out_dir, existing, make_out_dir
from ..common.units import DEG_PER_RAD
from ..sim.distributions import generate_columns
from ..sim.factors import FACTORS
from ._config import METRICS, StudyConfig, build_controller
from ._scenario_set import ScenarioSet
from ._summary import batch_metrics, controller_summary, criteria_text, success

PLAN_FORMAT = "cranejax.robustness.plan/1"
_FLAGS = ("success", "failed", "nonfinite")  # written as 0/1 in metrics.csv
MAX_AUTO_BATCH = 256
#: a worker with nothing of its own left takes a batch of another worker's
#: program (and compiles that program again) only while that worker still has
#: this many of it to start: a rollout program takes 5-15 s to compile here,
#: one batch of 256 x 30 s 1-2 s to run (docs/startup.md, "Programs per study")
STEAL_MIN_LEFT = 8


class StudyError(ValueError):
    """A problem with the output folder (e.g. resuming a different study)."""


def make_scenario_set(cfg: StudyConfig) -> ScenarioSet:
    """The study's scenarios: loaded from ``study.scenario_file`` or sampled
    from ``[factors]`` (reproducible from ``study.seed``), then validated."""
    if cfg.scenario_file:
        try:
            sset = ScenarioSet.load(cfg.resolve_path(cfg.scenario_file))
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(f"study.scenario_file: {exc}") from None
    else:
        cols, cell, seeds = generate_columns(cfg.factors, cfg.seed, cfg.samples_per_cell, joint=cfg.fit)
        meta = {"study": cfg.name, "seed": cfg.seed, "samples_per_cell": cfg.samples_per_cell,
                "factors": {n: d.to_dict() for n, d in cfg.factors.items()}}
        if cfg.fit is not None:
            meta["plant_from_fit"] = cfg.fit.to_dict()
        sset = ScenarioSet(cols, cell, seeds, dict(cfg.sensor_base), meta)
    sset.plant = cfg.plant  # the nominal crane of [plant] (None: the paper's rig)
    sset.validate(cfg.dt)
    return sset


def envelope_times(cfg: StudyConfig) -> np.ndarray:
    """Time grid of the stored swing envelopes, s (float64)."""
    step = cfg.envelope_every or (0.05 if cfg.duration / 0.05 <= 1000 else cfg.duration / 1000)
    n = int(math.floor(cfg.duration / step + 1e-9))
    return np.arange(n + 1) * step


def auto_batch_size(cfg: StudyConfig, sset: ScenarioSet, in_flight: int | None = None) -> int:
    """Largest batch: ``run.batch_size``, or for "auto" the memory budget
    ``run.max_memory_mb`` over the recorded floats per scenario (q, dq, u, m̂,
    controller state ≈ 24 per sample, × 3 for temporaries) and over
    ``in_flight``, the batches that run at once (default: the local devices,
    one batch each, as ``_workers`` runs them), at most 256.  The budget is
    thus the whole process's, whatever its device count.  ``plan`` then
    evens the batches of each group out."""
    if cfg.batch_size != "auto":
        return int(cfg.batch_size)
    if in_flight is None:
        import jax

        in_flight = jax.local_device_count()
    rec = min(cfg.record_every_for(k.control_period) for k in sset.groups())
    per = (cfg.duration / rec + 1) * 24 * np.dtype(cfg.dtype).itemsize * 3
    return max(1, min(MAX_AUTO_BATCH, int(cfg.max_memory_mb * 2**20 // (per * max(1, in_flight)))))


def plan(cfg: StudyConfig, sset: ScenarioSet, batch_size: int) -> list:
    """Jobs as dicts (controller, program: its type, whose batches of one
    group share a compiled rollout, group index, group key, batch index,
    rows, size, file).  A group of n rows is cut into ceil(n / batch_size) batches
    of one size (at most ``batch_size``, evened out so that at most one
    batch is padded, by fewer rows than there are batches)."""
    jobs = []
    for ctrl in cfg.controllers:
        for gi, (key, rows) in enumerate(sset.groups().items()):
            n_b = math.ceil(len(rows) / batch_size)
            size = math.ceil(len(rows) / n_b)
            for bi in range(n_b):
                jobs.append({"controller": ctrl, "program": program_of(cfg, ctrl), "group": gi, "key": key,
                             "batch": bi, "size": size,
                             "rows": rows[bi * size:(bi + 1) * size],
                             "file": os.path.join("batches", ctrl, f"g{gi}-b{bi:05d}.npz")})
    return jobs


def shares_programs(cfg: StudyConfig) -> bool:
    """Whether the study runs its controllers through a ``LawSwitch`` (one
    rollout program per group): ``run.share_programs`` and more than one law."""
    return cfg.share_programs and len({s.type for s in cfg.controllers.values()}) > 1


def program_of(cfg: StudyConfig, ctrl: str) -> str:
    """The name of the compiled rollout controller ``ctrl`` runs in, per group:
    its law's type, or "laws" when the study shares programs (``shares_programs``)."""
    return "laws" if shares_programs(cfg) else cfg.controllers[ctrl].type


def switched(controllers: dict, name: str):
    """``controllers[name]`` as it runs in a study that shares programs: a
    ``LawSwitch`` of the first controller of each pytree structure (in
    ``controllers``' order), ``controllers[name]`` in place of its
    structure's and acting; the controller itself when all share one
    structure."""
    import jax

    from ..control.switch import LawSwitch

    reps = {}
    for c in controllers.values():
        reps.setdefault(jax.tree.structure(c), c)
    if len(reps) == 1:
        return controllers[name]
    own = jax.tree.structure(controllers[name])
    laws = [controllers[name] if k == own else c for k, c in reps.items()]
    return LawSwitch.of(laws, list(reps).index(own))


def _simulate_batch(cfg, sset, job, controller, env_t):
    import jax.numpy as jnp

    import cranejax as cj

    rows = job["rows"]
    padded = np.concatenate([rows, np.repeat(rows[-1:], job["size"] - len(rows))])
    key = job["key"]
    scen = sset.to_scenarios(padded, noisy=key.noisy)
    time = cfg.time_settings(key.control_period)
    rec = time.record_every
    traj = cj.simulate(controller, scen, time=time, dtype=jnp.float64 if cfg.dtype == "float64" else jnp.float32)
    m = batch_metrics(traj, sset.columns["m_c"][padded], cfg.residual_after, cfg.sway_tolerance)
    q = np.asarray(traj.q, dtype=float)
    swing = np.max(np.abs(q[:, :, 3:5]), axis=-1) * DEG_PER_RAD
    t_rec = np.arange(q.shape[1]) * rec
    env = np.stack([np.interp(env_t, t_rec, s) for s in swing]).astype(np.float32)
    n = len(rows)
    out = {k: v[:n] for k, v in m.items()}
    out["index"] = rows
    out["swing_envelope_deg"] = env[:n]
    return out


def _save_npz(path, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _load_batch(path):
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError):
        return None


#: what a study writes in its folder; a folder holding any of these (and no
#: plan.json to resume) is refused, so nothing is ever overwritten
OUTPUTS = ("plan.json", "config.toml", "scenarios.npz", "scenarios.csv", "batches", "metrics.csv", "summary.json",
           "*.png")


def _prepare_dir(cfg, out, resume, config_text, batch_size_override):
    plan_path = os.path.join(out, "plan.json")
    fp = cfg.fingerprint()
    check_out_dir(out, "--out")
    if os.path.exists(plan_path):
        if not resume:
            raise StudyError(f"--out {out}: folder already holds a study; add --resume to continue it "
                             "or choose a new folder")
        old = jsonio.load(plan_path)
        if old.get("fingerprint") != fp:
            raise StudyError(f"--resume: {out} holds a different study (its config, gains or scenario file "
                             "changed); choose a new --out")
        if batch_size_override is not None and batch_size_override != old["batch_size"]:
            raise StudyError(f"--batch-size {batch_size_override}: the interrupted run used {old['batch_size']}; "
                             "drop --batch-size to resume")
        sset = ScenarioSet.load(os.path.join(out, "scenarios.npz"))
        clear_claims(out)  # an interrupted multi-process run's; the processes claim anew
        if config_text is not None:  # [criteria], [figures], [run] may have changed
            atomic_write_bytes(os.path.join(out, "config.toml"), config_text.encode())
        return sset, int(old["batch_size"]), True
    mine = existing(out, OUTPUTS)
    if mine:
        raise StudyError(f"--out {out}: holds {', '.join(mine)} but no study to resume (no plan.json); "
                         "it is never overwritten, choose a new folder")
    sset = make_scenario_set(cfg)
    bs = batch_size_override if batch_size_override is not None else auto_batch_size(cfg, sset)
    make_out_dir(out, "--out")  # only now: a refused or failed start leaves nothing behind
    if config_text is not None:
        atomic_write_bytes(os.path.join(out, "config.toml"), config_text.encode())
    sset.save(os.path.join(out, "scenarios.npz"))
    sset.write_csv(os.path.join(out, "scenarios.csv"))
    groups = [{"label": k.label(), "n": int(len(v))} for k, v in sset.groups().items()]
    body = {"format": PLAN_FORMAT, "study": cfg.name, "fingerprint": fp, "batch_size": bs, "n_scenarios": len(sset),
            "controllers": list(cfg.controllers), "groups": groups}
    jsonio.write(plan_path, body)  # written last: marks a study
    return sset, bs, False


def run_study(cfg: StudyConfig, out: str, *, resume: bool = False, batch_size: int | None = None,
              progress: bool = True, figures: bool = True, config_text: str | None = None,
              stop_after: int | None = None) -> dict | None:
    """Run a study; write batch files, metrics.csv, summary.json and figures.

    Args:
      cfg: from ``load_config``.
      out: output folder (created).  An existing study there is only
        continued with ``resume=True`` (and only if its fingerprint matches).
      batch_size: scenarios per ``simulate`` call (default: ``run.batch_size``,
        "auto" = from ``run.max_memory_mb``).
      progress: show a tqdm progress bar on stderr (process 0 only).
      figures: write the PNG figures.
      config_text: the TOML text to copy to ``out/config.toml``.
      stop_after: run at most this many new batches, then return None
        without assembling (for tests and notebooks).
    Returns the summary dict as ``out/summary.json`` holds it (read back with
    ``cranejax.common.jsonio``: null for not available, inf for "inf"); on
    the processes other than 0 of a multi-process run, None once their share
    is done (process 0 assembles; see the module docstring).
    """
    import jax

    from ..common.devices import agree

    if cfg.dtype == "float64":
        if not jax.config.jax_enable_x64:
            raise ConfigError('simulation.dtype: float64 needs jax.config.update("jax_enable_x64", True) first')
    proc, nproc = jax.process_index(), jax.process_count()
    if proc == 0:
        sset, bs, resumed = agree(lambda: _prepare_dir(cfg, out, resume, config_text, batch_size), "study setup")
    else:  # process 0 prepared or checked the folder: read what it holds
        agree(lambda: None, "study setup")
        sset, bs, resumed = ScenarioSet.load(os.path.join(out, "scenarios.npz")), \
            int(jsonio.load(os.path.join(out, "plan.json"))["batch_size"]), True
    sset.plant = cfg.plant  # not stored in scenarios.npz: the config's (its fingerprint covers it)
    jobs = plan(cfg, sset, bs)
    env_t = envelope_times(cfg)
    todo = [j for j in jobs if _load_batch(os.path.join(out, j["file"])) is None]
    done_n = sum(len(j["rows"]) for j in jobs) - sum(len(j["rows"]) for j in todo)
    from tqdm import tqdm

    bar = tqdm(total=sum(len(j["rows"]) for j in jobs), initial=done_n, unit="run", disable=not progress or proc > 0,
               desc=cfg.name, file=sys.stderr, dynamic_ncols=True)
    if resumed and progress and proc == 0:
        bar.write(f"resuming {out}: {len(jobs) - len(todo)} of {len(jobs)} batches already done")
    try:
        jobs_here = todo if nproc == 1 else _my_jobs(out, todo, proc, nproc)
        ran, slowest = _run_jobs(cfg, sset, jobs_here, out, env_t, bar, stop_after, _workers(len(todo)))
        if stop_after is not None and ran >= stop_after and len(todo) > ran:
            return None
        if nproc > 1:
            if proc > 0:
                return None
            _wait_for_batches(out, jobs, bar, wait_bound(slowest))
            clear_claims(out)
    finally:
        bar.close()
    return assemble(cfg, out, sset, jobs, figures=figures)


def _workers(n_todo: int) -> list:
    """The devices that run batches side by side, one thread each: every
    local device when there are several and at least as many batches to
    run (each batch then runs whole on one device, and the devices compile
    their programs in parallel too); else ``[None]``: one thread, each batch
    split over the devices by ``simulate`` itself."""
    import jax

    local = jax.local_devices()
    return local if len(local) > 1 and n_todo >= len(local) else [None]


def _run_jobs(cfg, sset, jobs, out, env_t, bar, stop_after, workers) -> tuple:
    """Run the batches that the iterator ``jobs`` hands out, on ``workers``
    (``_workers``), writing each batch file; returns (batches run, slowest
    batch in s).  At most ``stop_after`` batches start."""
    import contextlib
    import threading

    import jax

    from ..sim import sharding

    lock = threading.Lock()
    cache, errors = {}, []
    state = {"started": 0, "slowest": 0.0, "compiled": set()}

    order = None if not isinstance(jobs, list) else \
        sorted(jobs, key=lambda j: (j["group"], j["program"])) if len(workers) > 1 else jobs
    taken = set()
    compiled = [set() for _ in workers]  # the (group, program) pairs each worker has run

    def pick(w):
        """Index into ``order`` of worker ``w``'s next batch (None: none for it),
        searching from ``w/len(workers)`` of the way down: first a program it
        has compiled, then one no worker has, then one whose worker still has
        at least ``STEAL_MIN_LEFT`` batches of it to start (compiling it again
        costs more than running a few of its batches)."""
        start = len(order) * w // len(workers)
        free = [i for i in list(range(start, len(order))) + list(range(start)) if i not in taken]
        prog = [(order[i]["group"], order[i]["program"]) for i in free]
        if len(workers) == 1:
            return free[0] if free else None
        left = {p: prog.count(p) for p in prog}
        anyone = set().union(*compiled)
        for rule in (lambda p: p in compiled[w], lambda p: p not in anyone, lambda p: left[p] >= STEAL_MIN_LEFT):
            i = next((i for i, p in zip(free, prog) if rule(p)), None)
            if i is not None:
                compiled[w].add((order[i]["group"], order[i]["program"]))
                return i
        return None

    def next_job(w):
        """The next batch for worker ``w``: from ``jobs`` (an iterator, e.g.
        of claims, shared), or, from a list, by ``pick`` (each worker then
        compiles its own programs: the compile cache is per device, so
        controllers of one structure share a program on one device)."""
        with lock:
            if errors or (stop_after is not None and state["started"] >= stop_after):
                return None
            if order is None:
                job = next(jobs, None)
            else:
                i = pick(w)
                job = None if i is None else order[i]
                taken.add(i)
            state["started"] += job is not None
            return job

    def built(name, friction):
        spec = cfg.controllers[name]
        # the LQR ignores friction (and its design takes seconds): build it once, as host arrays (any device)
        ckey = (name, friction if spec.type != "lqr" else None)
        if ckey not in cache:
            cache[ckey] = jax.device_get(build_controller(spec, cfg, friction))
        return cache[ckey]

    def controller(job):
        friction = job["key"].friction
        with lock:
            if not shares_programs(cfg):
                return built(job["controller"], friction)
            return switched({n: built(n, friction) for n in cfg.controllers}, job["controller"])

    def work(w, device):
        pin = (jax.default_device(device), sharding.one_device()) if device is not None else ()
        try:
            with contextlib.ExitStack() as stack:
                for ctx in pin:
                    stack.enter_context(ctx)
                while (job := next_job(w)) is not None:
                    t0 = time.perf_counter()
                    with lock:  # a program's first batch compiles it (seconds, with the bar still): say so
                        prog = (job["program"], job["group"], job["size"], w)
                        if prog not in state["compiled"]:
                            state["compiled"].add(prog)
                            bar.set_postfix_str(f"compiling {job['controller']} {job['key'].label()}")
                    res = _simulate_batch(cfg, sset, job, controller(job), env_t)
                    os.makedirs(os.path.dirname(os.path.join(out, job["file"])), exist_ok=True)
                    _save_npz(os.path.join(out, job["file"]), res)
                    with lock:
                        state["slowest"] = max(state["slowest"], time.perf_counter() - t0)
                        bar.set_postfix_str(f"{job['controller']} {job['key'].label()}")
                        bar.update(len(job["rows"]))
        except BaseException as exc:  # noqa: BLE001 - re-raised in the calling thread
            with lock:
                errors.append(exc)

    if len(workers) == 1:
        work(0, workers[0])
    else:
        threads = [threading.Thread(target=work, args=(w, d), daemon=True) for w, d in enumerate(workers)]
        for t in threads:
            t.start()
        try:
            for t in threads:
                while t.is_alive():
                    t.join(0.2)
        except BaseException:  # Ctrl-C: no new batch starts; finished ones are on disk
            with lock:
                errors.append(KeyboardInterrupt())
            raise
    if errors:
        raise errors[0]
    return state["started"], state["slowest"]


CLAIM = ".claim"


def _my_jobs(out, todo, proc, nproc):
    """The batches this process runs, in order: all of ``todo`` for one
    process; else the ones it claims (creating ``<batch file>.claim``
    exclusively, skipping finished batches), its search starting
    ``proc/nproc`` of the way down ``todo`` sorted by group and program
    (``plan``), so that processes rarely compile the same program."""
    for job in todo:
        os.makedirs(os.path.dirname(os.path.join(out, job["file"])), exist_ok=True)
    if nproc == 1:
        yield from todo
        return
    todo = sorted(todo, key=lambda j: (j["group"], j["program"]))  # a program's batches side by side
    start = len(todo) * proc // nproc
    for job in todo[start:] + todo[:start]:
        path = os.path.join(out, job["file"])
        if os.path.exists(path):
            continue
        try:
            fd = os.open(path + CLAIM, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            continue
        with os.fdopen(fd, "w") as fh:  # who runs it, for the curious
            fh.write(f"process {proc} of {nproc}, pid {os.getpid()}\n")
        yield job


def clear_claims(out) -> None:
    """Remove the claims of an earlier (interrupted) multi-process run."""
    for root, _, files in os.walk(os.path.join(out, "batches")):
        for f in files:
            if f.endswith(CLAIM):
                os.remove(os.path.join(root, f))


def wait_bound(slowest_s: float) -> float:
    """Seconds process 0 waits without a new batch file from the others
    before it gives up: 120 s plus 5 × its own slowest batch (compile
    included)."""
    return 120.0 + 5.0 * slowest_s


def _wait_for_batches(out, jobs, bar, bound_s: float, poll_s: float = 0.2) -> None:
    """Wait until every batch file exists; StudyError after ``bound_s``
    seconds in which none appeared."""
    missing = [j for j in jobs if not os.path.exists(os.path.join(out, j["file"]))]
    last = time.monotonic()
    while missing:
        still = [j for j in missing if not os.path.exists(os.path.join(out, j["file"]))]
        if len(still) < len(missing):
            bar.update(sum(len(j["rows"]) for j in missing) - sum(len(j["rows"]) for j in still))
            last = time.monotonic()
        missing = still
        if missing and time.monotonic() - last > bound_s:
            raise StudyError(f"{out}: no batch finished in {bound_s:.0f} s; {len(missing)} of {len(jobs)} missing "
                             f"(e.g. {missing[0]['file']}): another process stopped? Run all processes again with "
                             "--resume")
        if missing:
            time.sleep(poll_s)


def load_results(cfg: StudyConfig, out: str, sset: ScenarioSet | None = None) -> dict:
    """Per-controller results from the batch files in ``out``: controller →
    dict of arrays ordered by scenario index (every metric of ``METRICS``,
    ``swing_envelope_deg`` (N, T_env), ``group`` (N,)).  Raises StudyError
    when a batch is missing."""
    if sset is None:
        sset = ScenarioSet.load(os.path.join(out, "scenarios.npz"))
    bs = jsonio.load(os.path.join(out, "plan.json"))["batch_size"]
    jobs = plan(cfg, sset, bs)
    n = len(sset)
    results = {}
    for ctrl in cfg.controllers:
        parts = []
        for j in jobs:
            if j["controller"] != ctrl:
                continue
            b = _load_batch(os.path.join(out, j["file"]))
            if b is None:
                raise StudyError(f"{out}: batch {j['file']} is missing; run again with --resume")
            b["group"] = np.full(len(b["index"]), j["group"])
            parts.append(b)
        merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        order = np.argsort(merged["index"], kind="stable")
        merged = {k: v[order] for k, v in merged.items()}
        assert np.array_equal(merged["index"], np.arange(n))
        merged["success"] = success(merged, cfg.criteria)
        results[ctrl] = merged
    return results


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    return repr(float(v))


def assemble(cfg: StudyConfig, out: str, sset: ScenarioSet, jobs=None, figures: bool = True) -> dict:
    """Build metrics.csv, summary.json and the figures from the batch files."""
    results = load_results(cfg, out, sset)
    groups = sset.groups()
    labels = [k.label() for k in groups]
    # per-scenario CSV
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    metric_cols = list(METRICS)
    w.writerow(["controller", "scenario", "cell", "group", *FACTORS, "seed", *metric_cols])
    for ctrl, r in results.items():
        for i in range(len(sset)):
            row = sset.row(i)
            w.writerow([ctrl, i, int(sset.cell[i]), labels[int(r["group"][i])]] + [_fmt(row[f]) for f in FACTORS]
                       + [row["seed"]] + [_fmt(r[m][i]) if m not in _FLAGS else str(int(r[m][i])) for m in metric_cols])
    atomic_write_bytes(os.path.join(out, "metrics.csv"), buf.getvalue().encode())
    # summary
    recs = sorted({cfg.record_every_for(k.control_period) for k in groups})
    summary = {
        "study": cfg.name,
        "n_scenarios": len(sset),
        "controllers": {c: {"type": s.type, **s.options} for c, s in cfg.controllers.items()},
        "settings": {"duration_s": cfg.duration, "dt_s": cfg.dt, "record_every_s": recs, "dtype": cfg.dtype,
                     "residual_swing_after_s": cfg.residual_after, "sway_tolerance_m": cfg.sway_tolerance},
        "groups": [{"label": k.label(), "n": int(len(v))} for k, v in groups.items()],
        "criteria": dict(cfg.criteria, rule=criteria_text(cfg.criteria)),
        "notes": ("success_rate and failure_rate count all scenarios. Metric percentiles are over scenarios that did "
                  "not fail (n_ok); final errors and m̂c error as absolute values; \"inf\" = never settled, null = "
                  "not available (no scenario to describe, or a mean over values that include inf). A failed "
                  "scenario went non-finite, left the cable bounds or reached a 90° swing; its final errors, "
                  "residual swing, settling times and m̂c are not available (nan in metrics.csv)."),
        "results": {c: controller_summary(r, r["group"], labels) for c, r in results.items()},
    }
    jsonio.write(os.path.join(out, "summary.json"), summary)
    summary = jsonio.load(os.path.join(out, "summary.json"))  # what the file holds, read back
    if figures:
        from . import _figures

        _figures.write_all(cfg, sset, results, envelope_times(cfg), out)
    return summary



def redraw(out: str, into: str | None = None) -> list:
    """Draw a finished study's figures again from what it saved in ``out``
    (config.toml, plan.json, scenarios.npz, batches/), into ``into`` (default
    ``out``): no simulation.  Returns the paths written; raises StudyError
    naming what is missing."""
    from . import _figures
    from ._config import load_config

    missing = [n for n in ("config.toml", "plan.json", "scenarios.npz", "batches") if not os.path.exists(os.path.join(out, n))]
    if missing:
        raise StudyError(f"DIR {out}: not a robustness study folder (no {', '.join(missing)})")
    cfg = load_config(os.path.join(out, "config.toml"))
    sset = ScenarioSet.load(os.path.join(out, "scenarios.npz"))
    return _figures.write_all(cfg, sset, load_results(cfg, out, sset), envelope_times(cfg), into or out)
