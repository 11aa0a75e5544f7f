"""The FastAPI application: REST API under /api/v1, the dashboard at /, jobs in worker processes."""

from __future__ import annotations

import importlib.util
import logging
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.routing import compile_path

from .api.deps import ConnectionPool, StoreGate
from .api.errors import install_error_handlers
from .api.errors import problem as problem_response
from .api.routes import cell, events, health, jobs, monitor, robots, tasks, thermal_models, viewer
from .api.security import SameOriginWrites
from .jobs import JobRunner
from .limits import BodySizeLimit
from .schemas.common import Problem
from .seed import queue_demo_job, seed_demo_data
from .settings import Settings
from .store import migrate, open_database
from .store.transactions import write_transaction

__all__ = ["create_app", "web_directory"]

log = logging.getLogger("thermopt")


def web_directory(settings: Settings) -> Path | None:
    """The dashboard's files: THERMOPT_WEB_DIR, the checkout's web/, or the installed copy."""
    if settings.web_dir is not None:
        return settings.web_dir
    checkout = Path(__file__).resolve().parents[1] / "web"
    if (checkout / "index.html").is_file():
        return checkout
    # Installed from the wheel: thermopt_web is a data-only (namespace) package.
    spec = importlib.util.find_spec("thermopt_web")
    for location in (spec.submodule_search_locations or []) if spec is not None else []:
        if (Path(location) / "index.html").is_file():
            return Path(location)
    return None


def prepare_store(settings: Settings) -> None:
    """Create or migrate the store, seed it, and check that it takes writes (a read-only store fails here)."""
    db = open_database(settings.database_path, create=True)
    try:
        with write_transaction(db):  # a read-only file or disk refuses this (SQLITE_READONLY)
            (version,) = db.execute("PRAGMA user_version").fetchone()
            db.execute(f"PRAGMA user_version = {int(version)}")
        applied = migrate(db)
        if applied:
            log.info("store %s: applied migrations %s", settings.database_path, applied)
        if settings.seed_demo and seed_demo_data(db):
            log.info(
                "store %s: seeded the demo data (Rx90, its thermal model, built-in tasks)",
                settings.database_path,
            )
            if settings.demo_job:
                job_id = queue_demo_job(db)
                log.info("queued demo job %d: the simple task, bang-zero-bang tuning", job_id)
    finally:
        db.close()


def _start_viewer(settings: Settings):
    if not settings.viewer_enabled:
        return None
    try:
        from .viewer import RobotViewer

        v = RobotViewer(host=settings.viewer_host, port=settings.viewer_port)
        v.start()
        return v
    except Exception:  # the 3D view is optional: the service runs without it
        log.exception("the 3D viewer did not start; the dashboard runs without it")
        return None


def _add_api_fallback(app: FastAPI) -> None:
    """Unmatched /api paths: 405 with the real ``Allow`` when the path exists, else 404.

    Without it the dashboard's mount at ``/`` answers them (a static-file 404 or 405).
    """
    known: list[tuple[re.Pattern, int, set[str]]] = []

    def methods_for(path: str) -> list[str]:
        if not known:  # the API's own description of itself, built once
            for template, ops in app.openapi()["paths"].items():
                regex = compile_path(template)[0]
                known.append((regex, template.count("{"), {m.upper() for m in ops}))
        matches = [(params, ms) for regex, params, ms in known if regex.match(path)]
        if not matches:
            return []
        # /tasks/validate is that path, not /tasks/{task_id}: the most literal template decides
        fewest = min(params for params, _ in matches)
        return sorted({m for params, ms in matches if params == fewest for m in ms})

    @app.api_route(
        "/api/{rest:path}",
        methods=["GET", "POST", "PUT", "PATCH", "DELETE", "OPTIONS", "HEAD"],
        include_in_schema=False,
    )
    def api_fallback(request: Request, rest: str) -> JSONResponse:
        allowed = methods_for(request.url.path)
        if allowed:
            return problem_response(
                405,
                f"{request.method} is not allowed on {request.url.path}; use {', '.join(allowed)}",
                request,
                headers={"Allow": ", ".join(allowed)},
            )
        return problem_response(404, f"no resource at {request.url.path}; see /docs", request)


def _operation_id(route: APIRoute) -> str:
    return route.name


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: from the environment)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        prepare_store(settings)
        runner = JobRunner(
            settings.database_path,
            settings.max_workers,
            executor=settings.executor,
            executor_address=settings.executor_address,
        )
        app.state.runner = runner
        runner.start()
        app.state.viewer = _start_viewer(settings)
        # A lock gives SQLITE_BUSY a little before the gate's own deadline: both answer 503.
        busy_s = max(0.1, 0.8 * settings.store_timeout_s)
        app.state.db_pool = ConnectionPool(settings.database_path, busy_timeout_s=busy_s)
        app.state.store = StoreGate(app.state.db_pool, timeout_s=settings.store_timeout_s)
        app.state.health = health.HealthProbe(settings.database_path)
        app.state.opcua = None
        if settings.opcua_endpoint:
            from .opcua import OpcUaBridge

            app.state.opcua = OpcUaBridge(settings.database_path, settings.opcua_endpoint)
            await app.state.opcua.start()
        try:
            yield
        finally:
            if app.state.opcua is not None:
                await app.state.opcua.stop()
            app.state.health.close()
            app.state.store.close()
            app.state.db_pool.close()
            runner.stop()
            if app.state.viewer is not None:
                app.state.viewer.stop()

    web = web_directory(settings)
    # Swagger UI from the vendored copy: the default loads it from a CDN, out of reach of an air-gapped cell.
    local_docs = web is not None and (web / "vendor" / "swagger-ui" / "swagger-ui-bundle.js").is_file()
    problem = {"model": Problem, "content": {"application/problem+json": {}}}
    app = FastAPI(
        responses={
            400: problem
            | {"description": "the body could not be read (not decodable), or a Host not allowed"},
            401: problem | {"description": "a write without the bearer token (THERMOPT_API_TOKEN)"},
            403: problem | {"description": "a state-changing request from another origin (CSRF)"},
            405: problem
            | {"description": "the method is not allowed on this path (Allow names the ones that are)"},
            413: problem | {"description": "the body is over THERMOPT_MAX_BODY_BYTES"},
            415: problem | {"description": "a state-changing request whose body is not application/json"},
            404: problem | {"description": "no such resource (the field names it)"},
            409: problem | {"description": "contradicts what is stored"},
            422: problem | {"description": "invalid input: each problem names its field"},
            503: problem
            | {
                "description": "the store is locked, frozen or failing; retry after Retry-After seconds",
                "headers": {"Retry-After": {"schema": {"type": "integer"}}},
            },
            507: problem | {"description": "the store's disk is full"},
        },
        docs_url=None if local_docs else "/docs",
        redoc_url=None,
        title="thermopt",
        version="0.1.0",
        summary="Shortest robot-cell cycles under stabilised-temperature constraints (Rx90 cell).",
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
    )
    app.state.settings = settings
    app.state.viewer = None
    app.state.model_cache = {}
    install_error_handlers(app)
    api = APIRouter(prefix="/api/v1")
    for module in (health, robots, thermal_models, tasks, jobs, monitor, cell, events, viewer):
        api.include_router(module.router)
    app.include_router(api)
    _add_api_fallback(app)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SameOriginWrites, allowed_origins=settings.origin_list())
    # DNS rebinding: a page of another site resolved to 127.0.0.1 sends its own Host; refuse it.
    app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.host_names(), www_redirect=False)

    if local_docs:

        @app.get("/docs", include_in_schema=False)
        def swagger_ui() -> HTMLResponse:
            return get_swagger_ui_html(
                openapi_url=app.openapi_url or "/openapi.json",
                title="thermopt API",
                swagger_js_url="/vendor/swagger-ui/swagger-ui-bundle.js",
                swagger_css_url="/vendor/swagger-ui/swagger-ui.css",
                swagger_favicon_url="/vendor/swagger-ui/favicon-32x32.png",
                # the default validator badge fetches https://validator.swagger.io
                swagger_ui_parameters={"validatorUrl": None},
            )

    if web is not None:
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
    else:

        @app.get("/", include_in_schema=False)
        def no_dashboard() -> JSONResponse:
            return JSONResponse({"detail": "the dashboard's files are not installed; the API is at /docs"})

    return app
