"""The web application: a Starlette app (ASGI) on uvicorn, every asset served from the package.

Routes (JSON unless noted): ``/`` the page; ``/static/*`` its scripts; ``/api/scenarios`` built-in and
uploaded scenarios; ``/api/scenarios/{id}/form`` the form of one; ``POST /api/scenarios`` an upload
(the file's bytes as the body, ``?name=FILE.toml``); ``/api/runs`` past runs; ``POST /api/runs`` a new
prediction (``{"scenario", "values", "warm", "robustness_n"}``); ``POST /api/runs/{id}/cancel`` and
``/resume``; ``/api/runs/{id}`` its summary, ``/plots``, ``/scene``, ``/files/{name}`` a download;
``/api/events`` progress as server-sent events. Every error is a JSON ``{"error": one line}``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import time
from pathlib import Path

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from gaitpredict.errors import GaitError
from gaitpredict.serve import form as F
from gaitpredict.serve import views, warm
from gaitpredict.serve.jobs import Busy, Jobs
from gaitpredict.serve.store import MAX_UPLOAD_BYTES, Store

STATIC = Path(__file__).with_name("static")
#: The largest JSON body a request may send (bytes).
MAX_JSON_BYTES = 64 * 1024


def subjects() -> list[dict]:
    """The built-in subject and every subject added with ``gaitpredict subject add``."""
    from gaitpredict.data import subjects as SJ

    out = [{"id": SJ.BUILT_IN, "title": "C0: the subject of Falisse et al. 2019 (built-in model)"}]
    for name in SJ.names():
        try:
            cycles = len(SJ.info(name).get("cycles", []))
        except GaitError:
            continue
        out.append({"id": name, "title": f"{name} (added subject, {cycles} cycles)"})
    return out


class TooLarge(GaitError):
    """A request body over its limit."""


def _error(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": message.splitlines()[0][:500] if message else "error"}, status_code=status)


def _guarded(handler):
    """A route whose GaitErrors answer as one-line JSON errors (404 for unknown runs and files)."""
    async def wrapped(request: Request):
        try:
            return await handler(request)
        except Busy as exc:
            return _error(str(exc), 429)
        except TooLarge as exc:
            return _error(str(exc), 413)
        except GaitError as exc:
            msg = str(exc)
            return _error(msg, 404 if "no such" in msg or msg.endswith("(yet)") else 400)
    wrapped.__name__ = handler.__name__
    return wrapped


async def _body(request: Request, limit: int) -> bytes:
    declared = request.headers.get("content-length")
    if declared is not None and (not declared.isdigit() or int(declared) > limit):
        raise TooLarge(f"request body of {declared} bytes; at most {limit} are accepted")
    data = b""
    async for chunk in request.stream():
        data += chunk
        if len(data) > limit:
            raise TooLarge(f"request body over {limit} bytes; at most {limit} are accepted")
    return data


async def _json(request: Request) -> dict:
    try:
        data = json.loads(await _body(request, MAX_JSON_BYTES) or b"{}")
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise GaitError("request body: not valid JSON") from None
    if not isinstance(data, dict):
        raise GaitError("request body: expected a JSON object")
    return data


def create_app(runs: Path, *, start_queue: bool = True, max_waiting: int = 4) -> Starlette:
    """The application over the runs folder ``runs``."""
    store = Store(runs)
    jobs = Jobs(store, max_waiting=max_waiting)

    async def index(request):
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def subject_list(request):
        return JSONResponse(await run_in_threadpool(subjects))

    async def scenarios(request):
        return JSONResponse(await run_in_threadpool(store.scenarios))

    async def scenario_form(request):
        from gaitpredict.scenarios import files as S

        spec = store.scenario_spec(request.path_params["sid"])
        scenario, text = await run_in_threadpool(S.load, spec)
        return JSONResponse({"id": request.path_params["sid"], "name": scenario.name, "title": scenario.title,
                             "description": scenario.description, "fields": F.fields(scenario)})

    async def upload(request):
        name = request.query_params.get("name", "")
        store.upload_path(name)  # the name is checked before the body is read
        data = await _body(request, MAX_UPLOAD_BYTES)
        return JSONResponse({"id": await run_in_threadpool(store.save_upload, name, data)})

    def _queued(run: dict) -> dict:
        """A run's summary with what only the queue knows: waiting or running in this server."""
        if jobs.running is not None and jobs.running[0] == run["id"]:
            return run | {"state": "running"}
        if any(r == run["id"] for r, _ in jobs.waiting):
            return run | {"state": "queued"}
        return run

    async def runs_list(request):
        return JSONResponse([_queued(r) for r in await run_in_threadpool(store.runs)])

    async def run_new(request):
        body = await _json(request)
        out = await run_in_threadpool(_new_run, body)
        try:  # here, on the event loop's thread, which owns the queue and its listeners
            out["place"] = jobs.submit(out["id"])
        except GaitError:
            shutil.rmtree(store.run_dir(out["id"], exists=False), ignore_errors=True)
            raise
        return JSONResponse(out, status_code=201)

    def _new_run(body: dict) -> dict:
        from gaitpredict.scenarios import files as S
        from gaitpredict.scenarios.schema import compile_scenario

        subject = body.get("subject", "built-in")
        known = [x["id"] for x in subjects()]
        if subject not in known:
            raise GaitError(f"subject {str(subject)[:40]!r}: not a subject of this server ({', '.join(known)})")
        sid = body.get("scenario", S.DEFAULT)
        spec = store.scenario_spec(sid)
        base, text = S.load(spec)
        edits = F.edits(body.get("values") or {}, base)
        if subject != base.subject:
            edits.append(f"subject={subject}")
        scenario, _ = S.load(spec, edits)  # the strict reader checks every edit (and the subject's cycles)
        cfg = compile_scenario(scenario)
        n = body.get("robustness_n", 0)
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= 1000:
            raise GaitError(f"robustness_n: expected an integer in [0, 1000], found {n!r}")
        source = warm.nearest(store, scenario.name, S.dump(scenario), cfg.scenario.space.labels()) \
            if body.get("warm", True) else None
        if jobs.waiting and len(jobs.waiting) >= jobs.max_waiting:
            raise Busy(f"{len(jobs.waiting)} predictions are waiting already; try again when one has finished")
        run_id = store.new_run_id(scenario.name)
        d = store.run_dir(run_id, exists=False)
        d.mkdir()
        from gaitpredict.rundir import write_text

        write_text(d / "scenario.toml", text)
        store.write_spec(run_id, {"scenario": sid, "family": scenario.name, "subject": scenario.subject, "edits": edits,
                                  "warm_from": source, "robustness_n": n, "created": time.time()})
        return {"id": run_id, "warm_from": source, "edits": edits}

    async def run_get(request):
        return JSONResponse(_queued(await run_in_threadpool(store.summary, store.run_dir(request.path_params["rid"]).name)))

    async def run_cancel(request):
        jobs.cancel(store.run_dir(request.path_params["rid"]).name)
        return JSONResponse({"cancelled": True})

    async def run_resume(request):
        rid = store.run_dir(request.path_params["rid"]).name
        state = _queued(store.summary(rid))["state"]
        if state not in ("cancelled", "failed", "unknown"):
            raise GaitError(f"run {rid}: {state}; only a cancelled, failed or interrupted run resumes")
        store.write_spec(rid, store.spec(rid) | {"cancelled": False})
        return JSONResponse({"place": jobs.submit(rid, resume=True)})

    def _finished(rid: str) -> Path:
        d = store.prediction_dir(rid)
        if not (d / "prediction.json").is_file():
            raise GaitError(f"run {rid}: no prediction (yet)")
        return d

    async def run_plots(request):
        return JSONResponse(await run_in_threadpool(views.plots, _finished(request.path_params["rid"])))

    async def run_scene(request):
        return JSONResponse(await run_in_threadpool(views.scene, _finished(request.path_params["rid"])))

    async def run_file(request):
        rid, name = request.path_params["rid"], request.path_params["name"]
        if name == "report.html":
            await run_in_threadpool(views.report, _finished(rid))
        path = store.download(rid, name)
        media = "text/html" if path.suffix == ".html" else "application/json" if path.suffix == ".json" else "text/plain"
        return FileResponse(path, media_type=media, filename=path.name if path.suffix != ".html" else None)

    async def events(request):
        queue = jobs.listen()

        async def stream():
            try:
                yield "retry: 2000\n\n"
                for e in jobs.snapshot():
                    yield f"data: {json.dumps(e)}\n\n"
                while True:
                    try:
                        e = await asyncio.wait_for(queue.get(), timeout=15)
                        yield f"data: {json.dumps(e)}\n\n"
                    except TimeoutError:
                        yield ": keep-alive\n\n"
            finally:
                jobs.listeners.discard(queue)
        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

    async def not_found(request, exc):
        return _error(f"{request.url.path[:80]}: not found", 404)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        task = None
        if start_queue:
            jobs.recover()
            task = asyncio.create_task(jobs.loop())
        try:
            yield
        finally:
            if task is not None:
                task.cancel()
            jobs.shutdown()

    g = _guarded
    routes = [
        Route("/", index), Route("/favicon.ico", lambda request: Response(status_code=204)),
        Route("/api/subjects", g(subject_list)), Route("/api/scenarios", g(scenarios)),
        Route("/api/scenarios", g(upload), methods=["POST"]), Route("/api/scenarios/{sid:str}/form", g(scenario_form)),
        Route("/api/runs", g(runs_list)), Route("/api/runs", g(run_new), methods=["POST"]),
        Route("/api/runs/{rid:str}", g(run_get)), Route("/api/runs/{rid:str}/cancel", g(run_cancel), methods=["POST"]),
        Route("/api/runs/{rid:str}/resume", g(run_resume), methods=["POST"]),
        Route("/api/runs/{rid:str}/plots", g(run_plots)), Route("/api/runs/{rid:str}/scene", g(run_scene)),
        Route("/api/runs/{rid:str}/files/{name:str}", g(run_file)), Route("/api/events", events),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    app = Starlette(routes=routes, lifespan=lifespan, exception_handlers={404: not_found})
    app.state.jobs, app.state.store = jobs, store
    return app

