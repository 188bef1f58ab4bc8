"""The FastAPI app: `uvicorn service.main:app`."""

from __future__ import annotations

import asyncio
import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import structlog
from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from metafollower import __version__
from service import logs, metrics, openapi, problems
from service.adaptations import routes as adaptations
from service.api import admin, health, profile, serving, style
from service.config import Settings, get_settings
from service.drivers import routes as drivers
from service.events import routes as events
from service.jobs import routes as jobs
from service.middleware import BodyLimit, RequestMetrics
from service.models import routes as models
from service.startup import build_state

log = structlog.get_logger("metafollower.service")
DOCS_ASSETS = "/docs/assets"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.mf = build_state(settings)
        # What start-up built (torch, the model, the ORM: about 400,000 objects) lives as long
        # as the process: out of the collector's sight, a full collection no longer walks it.
        # Each such walk took about 300 ms with the GIL held, a stall of every request.
        gc.collect()
        gc.freeze()
        lag = asyncio.create_task(metrics.watch_event_loop())
        try:
            yield
        finally:
            lag.cancel()
            if app.state.mf.watcher is not None:
                app.state.mf.watcher.stop()
            app.state.mf.jobs.shutdown(wait=False)
            app.state.mf.adapter.shutdown()
            app.state.mf.db.dispose()

    logs.configure(settings.log_level, settings.log_json)
    # /docs and /redoc from assets installed with the service (fastapi-offline bundles Swagger
    # UI and ReDoc): the page works where no CDN is reachable, as on many fleet back-ends.
    app = FastAPIOffline(
        static_url=DOCS_ASSETS,
        title="MetaFollower",
        version=__version__,
        summary="Personalised car-following: a meta-learned LSTM-IDM adapted to each driver.",
        lifespan=lifespan,
    )
    problems.install(app)
    openapi.install(app)
    for router in (
        health.router,
        models.router,
        drivers.router,
        events.router,
        adaptations.router,
        serving.router,
        style.router,
        profile.router,
        jobs.router,
        admin.router,
    ):
        app.include_router(router)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(RequestMetrics)
    return app


app = create_app()
