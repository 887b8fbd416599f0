"""The browser operator: a local web app (FastAPI, served by uvicorn on 127.0.0.1) on which a person
sees the colour and height observation with the proposed gripper drawn on it, drags it to move it,
turns it with the wheel or the Q and E keys, and accepts; the page also shows the dataset size and the
background training's progress.

The API the page uses (JSON):

    GET  /api/state                      the current proposal (or none), the workspace, the gripper, progress
    GET  /api/image/{request}/{kind}.png the observation of a proposal: kind "color" or "height"
    POST /api/correction                 {"request": int, "x": m, "y": m, "theta": rad}: the corrected pose

Malformed requests get a 4xx with a message (422: not the expected JSON; 400: a pose outside the
workspace or not finite; 404: no such image; 409: not the proposal waiting for an answer); none of them
reaches the dataset.

A page on another site must not reach the app (its corrections move a real robot). Served on one
address, every request whose `Host` is not that address (with any of the loopback names, on a loopback
address) and port is refused (421), and so is a POST whose `Origin` is not the page's own (403), so DNS
rebinding finds nothing to talk to. Served on anything but a loopback address, the app also requires a
token (printed in its URL, `?token=...`; the page keeps it in a same-site cookie named after the port and
drops it from the address bar; other clients send it as the `X-P3-Token` header) on every request (401
without it), and warns. Served on every interface (`0.0.0.0`, `::`), any `Host` is answered and the
token alone guards the app.
"""

from __future__ import annotations

import hmac
import io
import ipaddress
import math
import secrets
import socket
import sys
import threading
import time
from collections.abc import Callable
from importlib import resources

import numpy as np

from .._core import SE2, Gripper, P3Error, Workspace
from ..grid import off_workspace
from .operators import Correction, Proposal

__all__ = ["BrowserOperator", "create_app"]

try:
    import uvicorn
    from fastapi import FastAPI, HTTPException, Request
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import HTMLResponse, JSONResponse, Response
    from pydantic import BaseModel, ConfigDict, Field
except ImportError as e:  # the core install stays lean
    raise ImportError(f"the browser operator needs the teach extra: pip install 'p3[teach]' ({e})") from None

MAX_ANGLE = 1000.0  # radians; larger values are certainly not a person's rotation
TOKEN_COOKIE = "p3_teach_token_{port}"  # per port: cookies ignore ports, and two sessions must not share one
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]")


def is_loopback(host: str) -> bool:
    """Whether `host` (an address or "localhost") is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class CorrectionRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    request: int = Field(ge=1)
    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    theta: float = Field(allow_inf_nan=False)


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def _height_png(height: np.ndarray) -> bytes:
    """Heights as a viridis image, 0 to the tallest object (at least 5 cm) over the colour range."""
    from matplotlib import colormaps

    top = max(float(np.nanmax(height)) if height.size else 0.0, 0.05)
    rgba = colormaps["viridis"](np.clip(np.nan_to_num(height) / top, 0.0, 1.0))
    return _png((rgba[..., :3] * 255).astype(np.uint8))


def _pose_dict(pose: SE2 | None) -> dict | None:
    return None if pose is None else {"x": pose.x, "y": pose.y, "theta": pose.theta}


class BrowserOperator:
    """An `Operator` answered by a person in a browser at `url`. `status` (optional) returns the
    progress to show (`p3.teach.training_status(out)`: dataset size and training step). `port=0` picks
    a free port. `timeout` (seconds, None: forever) bounds the wait for one answer."""

    def __init__(
        self,
        workspace: Workspace,
        host: str = "127.0.0.1",
        port: int = 8765,
        status: Callable[[], dict] | None = None,
        gripper: Gripper | None = None,
        timeout: float | None = None,
    ) -> None:
        self.workspace = workspace
        self.gripper = gripper or Gripper()
        self.status = status or (lambda: {})
        self.timeout = timeout
        self._cond = threading.Condition()
        self._request = 0
        self._proposal: Proposal | None = None
        self._answer: Correction | None = None
        self._images: dict[str, bytes] = {}
        self._closed = False
        self.app = create_app(self)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as e:
            sock.close()
            raise P3Error(f"cannot serve the teaching page on {host}:{port} ({e}); choose another --port") from None
        self.host, self.port = host, sock.getsockname()[1]
        # Served beyond this machine, anyone on the network could post corrections: a token is needed.
        self.token = None if is_loopback(host) else secrets.token_urlsafe(16)
        if self.token is not None:
            sys.stderr.write(
                f"p3 teach: warning: the teaching page is served on {host}, reachable from other machines; every request needs the token in "
                f"{self.url}\n"
            )
        self._server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning", lifespan="off"))
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]}, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10
        while not self._server.started and self._thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        if not self._server.started:
            raise P3Error(f"the teaching page's server did not start on {self.url}")

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def allowed_hosts(self) -> set[str] | None:
        """The `Host` headers the app answers: its own address and port (every loopback name when it
        serves on one); None when it serves on every interface (the token guards it then)."""
        if self.host in ("0.0.0.0", "::"):
            return None
        host = f"[{self.host}]" if ":" in self.host else self.host
        names = {host, *LOOPBACK_NAMES} if is_loopback(self.host) else {host}
        return {f"{name}:{self.port}" for name in names}

    def token_given(self, request: Request) -> bool:
        if self.token is None:
            return True
        given = request.headers.get("x-p3-token") or request.cookies.get(TOKEN_COOKIE.format(port=self.port)) or request.query_params.get("token") or ""
        return hmac.compare_digest(given.encode(), self.token.encode())  # bytes: any text compares, in constant time

    def correct(self, proposal: Proposal) -> Correction:
        images = {"color": _png(np.ascontiguousarray(proposal.observation.color)), "height": _height_png(proposal.observation.height)}
        with self._cond:
            if self._closed:
                raise P3Error("the browser operator is closed")
            self._request += 1
            self._proposal, self._answer, self._images = proposal, None, images
            self._cond.notify_all()
            answered = self._cond.wait_for(lambda: self._answer is not None or self._closed, timeout=self.timeout)
            if self._closed and self._answer is None:
                raise P3Error("the browser operator was closed while waiting for an answer")
            if not answered:
                raise P3Error(f"no answer from the browser within {self.timeout} s")
            answer = self._answer
            self._proposal = None
            return answer

    def answer(self, body: CorrectionRequest) -> Correction:
        """Checks and records the page's answer to the waiting proposal."""
        problem = off_workspace(body.x, body.y, self.workspace)
        if problem:
            raise HTTPException(400, f"pose {problem}")
        if abs(body.theta) > MAX_ANGLE:
            raise HTTPException(400, f"theta {body.theta} is out of range (|theta| <= {MAX_ANGLE} rad)")
        with self._cond:
            if self._proposal is None or body.request != self._request:
                waiting = f"request {self._request} is waiting" if self._proposal is not None else "no proposal is waiting"
                raise HTTPException(409, f"request {body.request} is not the proposal waiting for an answer ({waiting})")
            proposed = self._proposal.pose
            pose = SE2(body.x, body.y, body.theta)
            accepted = math.isclose(pose.x, proposed.x, abs_tol=1e-12) and math.isclose(pose.y, proposed.y, abs_tol=1e-12) and math.isclose(pose.theta, proposed.theta, abs_tol=1e-12)
            self._answer = Correction(proposed if accepted else pose, accepted)
            self._cond.notify_all()
            return self._answer

    def state(self) -> dict:
        (x0, x1), (y0, y1), _ = self.workspace.bounds
        g = self.gripper
        with self._cond:
            p = self._proposal
            current = {
                "request": self._request if p is not None else None,
                "kind": p.kind if p is not None else None,
                "demo": p.demo if p is not None else None,
                "step": p.step if p is not None else None,
                "proposal": _pose_dict(p.pose) if p is not None else None,
                "pick": _pose_dict(p.pick) if p is not None else None,
            }
        return {
            **current,
            "workspace": {"x": [x0, x1], "y": [y0, y1], "pixel_size": self.workspace.pixel_size, "shape": list(self.workspace.shape)},
            "gripper": {"max_opening": g.max_opening, "pad_width": g.pad_width, "jaw_thickness": g.jaw_thickness},
            "status": self.status(),
        }

    def image(self, request: int, kind: str) -> bytes:
        with self._cond:
            if request != self._request or kind not in self._images:
                raise HTTPException(404, f"no image {kind!r} for request {request} (the current request is {self._request}; kinds: color, height)")
            return self._images[kind]

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._server.should_exit = True
        self._thread.join(timeout=10)

    def __enter__(self) -> BrowserOperator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def create_app(operator: BrowserOperator) -> FastAPI:
    """The FastAPI app of `operator` (served by the operator itself; exposed for tests)."""
    app = FastAPI(title="p3 teach", docs_url=None, redoc_url=None)
    page = resources.files("p3.teach").joinpath("static/teach.html").read_text()

    @app.middleware("http")
    async def guard(request: Request, call_next):
        host = request.headers.get("host", "")
        allowed = operator.allowed_hosts()
        if allowed is not None and host not in allowed:
            return JSONResponse({"detail": f"this app does not serve the host {host!r} (it serves {', '.join(sorted(allowed))})"}, status_code=421)
        origin = request.headers.get("origin")
        if request.method not in ("GET", "HEAD") and origin is not None and origin != f"http://{host}":
            return JSONResponse({"detail": f"requests from {origin!r} are refused: only the teaching page itself may post"}, status_code=403)
        if not operator.token_given(request):
            return JSONResponse({"detail": "this teaching page needs its token: open the URL that p3 teach printed"}, status_code=401)
        response = await call_next(request)
        if operator.token is not None and request.query_params.get("token") == operator.token:
            response.set_cookie(TOKEN_COOKIE.format(port=operator.port), operator.token, httponly=True, samesite="strict")
        return response

    @app.exception_handler(RequestValidationError)
    def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # Where and what, without echoing the input: FastAPI's own handler would echo a NaN and then
        # fail to encode it as JSON (a 500 instead of the 422).
        detail = [{"loc": [str(part) for part in e.get("loc", ())], "msg": e.get("msg", "invalid")} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.get("/", response_class=HTMLResponse)
    def index() -> str:
        return page

    @app.get("/api/state")
    def state() -> dict:
        return operator.state()

    @app.get("/api/image/{request}/{kind}.png")
    def image(request: int, kind: str) -> Response:
        return Response(operator.image(request, kind), media_type="image/png", headers={"Cache-Control": "no-store"})

    @app.post("/api/correction")
    def correction(body: CorrectionRequest) -> dict:
        answer = operator.answer(body)
        return {"accepted": answer.accepted, "pose": _pose_dict(answer.pose)}

    return app
