"""Jobs as the API shows them, submitting the fleet-wide ones, and the retraining job's work."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from metafollower.events import read_events, write_events
from service.errors import not_found
from service.events.service import export_events
from service.jobs import fleet, queries
from service.models.service import activate_model, active_model, register_model
from service.orm import Job
from service.schemas import JobAccepted, JobOut, RetrainIn
from service.state import AppState

# What a retraining job may set beyond events, output and seed (RetrainIn's fields), by the
# trainer's option names.
TRAIN_OPTIONS = (
    "quick",
    "meta_iters",
    "pretrain_iters",
    "lag",
    "learned_lag",
    "speed_weight",
    "standstill_start",
)


class Retrained(BaseModel):
    """A retraining job's result."""

    version: str
    path: str
    stored_events: int | None  # None: trained by an earlier attempt of the job
    resumed: bool
    registered: str
    activated: bool | None = None
    readapt_job: str | None = None


def job_out(job: Job, progress: dict[str, Any] | None = None) -> JobOut:
    """The job as the API shows it (`progress`: a fleet job's, counted from its items)."""
    return JobOut(
        job_id=job.id,
        kind=job.kind,
        status=job.status,  # type: ignore[arg-type]  # a JobStatus by construction
        created=job.created,
        started=job.started,
        finished=job.finished,
        params=job.params,
        result=job.result,
        error=job.error,
        attempts=job.attempts or 0,
        progress=progress if progress is not None else job.progress,
    )


def get_fleet_job(state: AppState, *, job_id: str, fleet_id: int) -> JobOut:
    """A job of the caller's fleet (NotFound for another fleet's: no leak)."""
    with state.db.reading() as s:
        job = queries.get_job(s, job_id=job_id)
        if job is None or job.fleet_id != fleet_id:
            raise not_found(f"job {job_id!r}")
        return job_out(job)


def get_job(state: AppState, *, job_id: str) -> JobOut:
    """Any job, a fleet job with its progress counted from its items."""
    with state.db.reading() as s:
        job = queries.get_job(s, job_id=job_id)
        if job is None:
            raise not_found(f"job {job_id!r}")
        return job_out(job, progress=fleet.progress(s, job))


def list_jobs(state: AppState, *, limit: int) -> list[JobOut]:
    """The newest jobs of every fleet."""
    with state.db.reading() as s:
        return [job_out(j) for j in queries.newest_jobs(s, limit=limit)]


def submit_readapt(state: AppState, *, version: str | None = None) -> JobAccepted:
    """Queue the re-adaptation of every driver with stored events (None: the active model)."""
    version = version or active_model(state).version
    job_id = state.jobs.submit(kind="readapt", fleet_id=None, params={"model_version": version})
    return JobAccepted(job_id=job_id, status="pending")


def submit_retrain(state: AppState, *, body: RetrainIn) -> JobAccepted:
    """Queue a retraining on the stored events (of `body.fleet` only, when named)."""
    fleet_id = None
    if body.fleet is not None:
        fleet_id = state.keys.fleet_id(body.fleet)
        if fleet_id is None:
            raise not_found(f"fleet {body.fleet!r}")
    params = {**body.model_dump(), "fleet_id": fleet_id}
    job_id = state.jobs.submit(kind="retrain", fleet_id=None, params=params)
    return JobAccepted(job_id=job_id, status="pending")


def retrain(
    state: AppState, *, params: dict[str, Any], fleet_id: int | None, job_id: str
) -> Retrained:
    """Run the trainer's CLI in a separate process on the stored (+ base) events, register
    the artifact and (`activate`) switch to it and start the fleet re-adaptation.

    Run again for the same job (its worker died), every step is idempotent: the artifact
    directory is the job's own (a finished training is not run again), registering a
    version registers it once, the re-adaptation job's id is derived from this job's."""
    out_root = state.settings.artifact_dir.resolve()
    out_root.mkdir(parents=True, exist_ok=True)
    out = out_root / f"retrain-{job_id}"
    resumed = (out / "manifest.json").exists()  # trained by an earlier attempt of the job
    stored = None if resumed else _train_into(state, params=params, fleet_id=fleet_id, out=out)
    registered = register_model(state, path=str(out))  # the manifest parsed once, there
    result = Retrained(
        version=registered.version,
        path=str(out),
        stored_events=stored,
        resumed=resumed,
        registered=registered.version,
    )
    if params.get("activate"):
        activate_model(state, version=registered.version, readapt=True)
        readapt_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"metafollower:readapt:{job_id}"))
        state.jobs.submit(
            kind="readapt",
            fleet_id=None,
            params={"model_version": registered.version, "after": job_id},
            job_id=readapt_id,
        )
        result.activated, result.readapt_job = True, readapt_id
    return result


def _train_into(state: AppState, *, params: dict[str, Any], fleet_id: int | None, out: Path) -> int:
    """Train in a scratch directory beside `out` (the job's: what a killed attempt left there
    is removed first), then rename: `out` is whole or absent."""
    scratch_root = out.with_name(f".{out.name}.partial")
    shutil.rmtree(scratch_root, ignore_errors=True)
    scratch_root.mkdir(parents=True)
    try:
        return _train_in(state, params=params, fleet_id=fleet_id, out=out, tmp=str(scratch_root))
    finally:
        shutil.rmtree(scratch_root, ignore_errors=True)


def _train_in(
    state: AppState, *, params: dict[str, Any], fleet_id: int | None, out: Path, tmp: str
) -> int:
    events_path = Path(tmp) / "events.csv"
    stored = export_events(state, fleet_id=fleet_id, path=events_path)
    base = params.get("base_events")
    if base:
        combined = read_events(base) + (read_events(events_path) if stored else [])
        write_events(combined, events_path)
    elif not stored:
        raise ValueError("no stored events and no base_events file: nothing to train on")
    scratch = Path(tmp) / "artifact"
    # The trainer's own `train --config FILE`: the job's options by the train command's
    # option names, so the service never re-states the trainer's command line.
    options = {"events": str(events_path), "out": str(scratch), "seed": params.get("seed", 0)}
    options |= {k: params[k] for k in TRAIN_OPTIONS if params.get(k) is not None}
    config = Path(tmp) / "train.json"
    config.write_text(json.dumps(options))
    cmd = [sys.executable, "-m", "trainer", "train", "--config", str(config)]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, check=False, preexec_fn=_die_with_parent
    )
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        message = f"trainer exited with {proc.returncode}: {tail[0]}"
        if proc.returncode == 2:  # the trainer refused its input: retrying cannot help
            raise ValueError(message)
        raise RuntimeError(message)  # killed, out of memory, …: retried
    scratch.replace(out)
    return stored


def _die_with_parent() -> None:
    """In the trainer's child process (Linux): SIGKILL it when the worker that started it dies,
    instead of leaving it training for a job whose message goes to another worker."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
