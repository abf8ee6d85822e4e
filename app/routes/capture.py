"""Record on the phone: the capture page of a visit, its gravity samples and its upload.

The page (``static/capture.js``) records with ``getUserMedia`` + ``MediaRecorder`` and samples
the phone's gravity through the recording; it posts the samples (``/capture/gravity``, a token
back) and then the video with that token (``/capture/recordings``). The upload is the visit's
ordinary one, except that the samples are moved beside the stored video before the analysis is
queued, so the worker calibrates from them (method ``device``).
"""

from __future__ import annotations

from functools import partial

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from app import storage
from app.deps import CsrfDep, CurrentUser, SessionDep, SettingsDep, VisitDep
from app.models import Recording
from app.routes.recordings import receive_upload
from app.services import capture
from app.services.capture import CaptureError
from app.services.recordings import SIDES
from app.templating import render

router = APIRouter(dependencies=[CsrfDep])


@router.get("/visits/{visit_id}/capture")
def capture_page(request: Request, user: CurrentUser, visit: VisitDep) -> Response:
    ctx = {"visit": visit, "patient": visit.patient, "sides": SIDES}
    return render(request, "capture.html", ctx)


@router.post("/visits/{visit_id}/capture/gravity")
async def capture_gravity(
    request: Request, settings: SettingsDep, user: CurrentUser, visit: VisitDep
) -> Response:
    """The phone's gravity samples, kept until their video arrives; answers {"token": ...}."""
    raw = await request.body()
    try:
        token = await run_in_threadpool(partial(capture.store_pending, raw, settings=settings))
    except CaptureError as exc:
        return JSONResponse({"ok": False, "error": exc.message}, status_code=400)
    return JSONResponse({"ok": True, "token": token}, status_code=201)


@router.post("/visits/{visit_id}/capture/recordings")
async def capture_upload(
    request: Request, session: SessionDep, settings: SettingsDep, user: CurrentUser, visit: VisitDep
) -> Response:
    """The recorded video (raw body), with ``?gravity=TOKEN`` from ``capture_gravity``: the
    visit's ordinary upload, the samples moved beside the stored video before it is queued."""
    token = request.query_params.get("gravity", "")
    try:
        capture.check_token(token)  # before the body streams: a bad token stores nothing
    except CaptureError as exc:
        return JSONResponse({"ok": False, "error": exc.message}, status_code=400)

    def attach(rec: Recording) -> dict[str, object]:
        assert rec.video_path is not None
        video = storage.media_path(rec.video_path, settings)
        return {"gravity": capture.attach(token, video, settings=settings)}

    return await receive_upload(request, session, settings, user, visit=visit,
                                default_filename="capture.webm", after_store=attach,
                                detail="phone capture")  # fmt: skip
