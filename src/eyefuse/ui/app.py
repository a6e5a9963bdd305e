"""The operator's page as an ASGI app (Starlette): the page, its live data, its actions.

| route | what |
|---|---|
| `GET /` | the page (`static/index.html`, plain HTML/JS, nothing fetched from elsewhere) |
| `GET /api/info` | the rig's name, whether this client may act, the image rate |
| `GET /api/state` | `RigView.snapshot()` once |
| `GET /api/image/{camera}` | the camera's latest JPEG |
| `WS /ws` | the snapshot each time it changes (at most every `push_s`); STOP from the page |
| `POST /api/control` | `{"action": "stop"/"start"/"pause"/"resume"/"survey", "marks": {...}}` |
| `POST /api/suggest` | `{"camera": name, "px": [u, v]}`: the other views' suggestions |

A suggestion (`ui.marking`) is computed in a worker thread, so that it holds up neither
the snapshots nor a STOP on the socket.

Security: a control action needs the rig key in this process (`Control`) and, when the
page has a token, the token in the `X-Eyefuse-Token` header (compared in constant time);
without it the page is view-only. Requests that a browser sends from another site (an
`Origin` whose host is not this page's) are refused, for control and the WebSocket
alike, so that a web page elsewhere cannot press STOP or START through the operator's
browser.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..errors import ConfigError
from .control import Control, NoKey, parse_marks
from .marking import NoSuggestions, Suggester
from .view import RigView

__all__ = ["TOKEN_HEADER", "PageSettings", "make_app"]

log = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
TOKEN_HEADER = "x-eyefuse-token"
_MAX_BODY = 64 * 1024
_NO_CACHE = {"Cache-Control": "no-store"}


@dataclass(frozen=True)
class PageSettings:
    """How the page serves.

    Attributes:
        token: what every control action must carry (None: none needed; only on loopback,
            `ui.server` enforces it).
        push_s: the shortest interval between two snapshots on the WebSocket, s.
        endpoints: where this process reaches the rig (shown on the page).
    """

    token: str | None = None
    push_s: float = 0.1
    endpoints: tuple[str, ...] = ()


def _same_origin(headers: Any) -> bool:
    """No Origin (not a browser's cross-site request), or one naming this page's host."""
    origin = headers.get("origin")
    if origin is None:
        return True
    host = headers.get("host", "")
    return urlsplit(origin).netloc == host


def make_app(
    view: RigView,
    control: Control,
    settings: PageSettings | None = None,
    suggester: Suggester | None = None,
) -> Starlette:
    """The page's app over `view` (what it shows) and `control` (what it does)."""
    settings = settings or PageSettings()
    suggester = suggester or NoSuggestions()

    def authorised(headers: Any) -> bool:
        if settings.token is None:
            return True
        given = headers.get(TOKEN_HEADER, "")
        return hmac.compare_digest(given.encode(), settings.token.encode())

    async def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers=_NO_CACHE)

    async def info(request: Request) -> Response:
        return JSONResponse(
            {
                "rig": view.rig,
                "endpoints": list(settings.endpoints),
                "has_key": control.can_act,
                "token_required": settings.token is not None,
                "authorised": authorised(request.headers),
                "image_hz": view.image_hz,
            },
            headers=_NO_CACHE,
        )

    async def state(request: Request) -> Response:
        return JSONResponse(view.snapshot(), headers=_NO_CACHE)

    async def image(request: Request) -> Response:
        got = view.image(request.path_params["camera"])
        if got is None:
            return JSONResponse({"error": "no image from this camera yet"}, 404)
        seq, jpeg = got
        return Response(jpeg, media_type="image/jpeg", headers=_NO_CACHE | {"X-Seq": str(seq)})

    async def body(request: Request) -> dict[str, Any]:
        data = await request.body()
        if len(data) > _MAX_BODY:
            raise ConfigError("request", f"{len(data)} bytes", f"at most {_MAX_BODY} bytes")
        try:
            parsed = json.loads(data or b"{}")
        except (ValueError, UnicodeDecodeError):
            raise ConfigError("request", "<not JSON>", "a JSON object") from None
        if not isinstance(parsed, dict):
            raise ConfigError("request", type(parsed).__name__, "a JSON object")
        return parsed

    async def act(request: Request) -> Response:
        if not _same_origin(request.headers):
            return JSONResponse({"error": "a request from another site is refused"}, 403)
        if not authorised(request.headers):
            return JSONResponse(
                {"error": "this page is view-only: a control action needs the page's token"}, 403
            )
        try:
            data = await body(request)
            action = data.get("action")
            if action == "stop":  # first, before anything else is looked at
                return JSONResponse({"ok": True, "action": "stop", "sent_ns": control.stop()})
            if action not in ("start", "pause", "resume", "survey"):
                raise ConfigError("action", action, "stop, start, pause, resume or survey")
            marks = parse_marks(data.get("marks")) if action == "start" else ()
            sent = control.act(action, marks)
        except NoKey as error:
            return JSONResponse({"error": str(error)}, 409)
        except ConfigError as error:
            return JSONResponse({"error": str(error)}, 400)
        return JSONResponse({"ok": True, "action": action, "sent_ns": sent})

    async def suggest(request: Request) -> Response:
        try:
            data = await body(request)
            camera, px = data.get("camera"), data.get("px")
            marks = parse_marks({camera: px}) if isinstance(camera, str) else None
            if not marks:
                raise ConfigError("camera", camera, "a camera name")
        except ConfigError as error:
            return JSONResponse({"error": str(error)}, 400)
        mark = marks[0]
        try:
            found = await asyncio.to_thread(suggester.suggest, mark.camera, (mark.u, mark.v))
        except Exception as error:  # nothing a click brings may take the page down
            log.exception("the suggestion failed")
            return JSONResponse({"error": f"no suggestion: {error}"}, 500)
        return JSONResponse(
            {
                "suggestions": {
                    name: {
                        "line": s.line,
                        "point_px": s.point_px,
                        "curve_px": s.curve_px,
                        "reason": s.reason,
                    }
                    for name, s in found.items()
                }
            }
        )

    async def live(socket: WebSocket) -> None:
        if not _same_origin(socket.headers):
            await socket.close(code=1008)
            return
        await socket.accept()
        event = asyncio.Event()
        view.listen(asyncio.get_running_loop(), event)
        receiving = asyncio.create_task(listen_for_stop(socket))
        sent = -1
        try:
            while True:
                if receiving.done():  # the page closed the socket
                    break
                if view.version != sent:
                    sent = view.version
                    await socket.send_text(json.dumps(view.snapshot()))
                    await asyncio.sleep(settings.push_s)
                event.clear()
                if view.version == sent:
                    try:
                        await asyncio.wait_for(event.wait(), timeout=1.0)
                    except TimeoutError:  # a snapshot each second: ages and presence
                        sent = -1
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            receiving.cancel()
            view.unlisten(event)

    async def listen_for_stop(socket: WebSocket) -> None:
        """STOP on the open socket: `{"action": "stop", "token": ...}` (the quickest way
        from the page to the robot; everything else goes to /api/control)."""
        try:
            while True:
                text = await socket.receive_text()
                try:
                    data = json.loads(text)
                except ValueError:
                    data = None
                if not isinstance(data, dict) or data.get("action") != "stop":
                    await socket.send_text(json.dumps({"type": "error", "error": "only stop"}))
                    continue
                given = data.get("token")
                reply: dict[str, Any]
                if not authorised({TOKEN_HEADER: given if isinstance(given, str) else ""}):
                    reply = {"type": "error", "error": "view-only: STOP needs the page's token"}
                elif not control.can_act:
                    reply = {"type": "error", "error": str(NoKey())}
                else:
                    reply = {"type": "stopped", "sent_ns": control.stop()}
                await socket.send_text(json.dumps(reply))
        except (WebSocketDisconnect, RuntimeError):
            return

    return Starlette(
        routes=[
            Route("/", index),
            Route("/api/info", info),
            Route("/api/state", state),
            Route("/api/image/{camera}", image),
            Route("/api/control", act, methods=["POST"]),
            Route("/api/suggest", suggest, methods=["POST"]),
            WebSocketRoute("/ws", live),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ]
    )
