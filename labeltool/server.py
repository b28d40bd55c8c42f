"""The labelling tool's HTTP server: standard-library ``ThreadingHTTPServer`` on loopback.

Routes (everything else is refused):

``GET /``, ``GET /static/NAME``
    The page and its own static files (a fixed list read at start-up).
``GET /frames/NNNNNN.png``
    A frame of the opened dataset (only frames listed at start-up, only regular files that resolve
    inside the dataset: a symlink out of it is refused).
``GET /api/session``
    Annotator, image size, frame list with done/labelled flags, the frame to resume at.
``GET /api/frame/N`` (optionally ``?u=..&v=..``)
    The frame's crop window -- centred on the annotator's click in the overview (``u, v``), else on the
    frame's best declared detection (``--detections``), else on the image centre; never on the ground
    truth -- and this annotator's label. Ground truth is *not* included.
``PUT /api/labels/N``
    Store this annotator's label of frame N (validated; a bad body is a 400 with a message and nothing
    is written).
``GET /api/review/N``
    Ground-truth and automatic tips of frame N, only once this annotator marked N done (403 before).

Request targets containing ``%``, ``..``, backslashes, empty segments or an absolute URL are refused
with 403 before routing. The ``Host`` header must name the loopback address the server is bound to (DNS
rebinding), and a ``PUT`` must be ``application/json`` from the page's own origin (CSRF).
"""

from __future__ import annotations

import json
import logging
import re
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from .data import LabelDataset
from .store import LabelStore, parse_label_payload, validate_annotator

__all__ = ["LOOPBACK_HOSTS", "STATIC_DIR", "LabelServer", "make_server"]

log = logging.getLogger("vsaa.labeltool")

STATIC_DIR = Path(__file__).with_name("static")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
MAX_BODY_BYTES = 64 * 1024
_CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                  ".css": "text/css; charset=utf-8", ".png": "image/png", ".svg": "image/svg+xml",
                  ".ico": "image/x-icon"}
_FRAME_RE = re.compile(r"^/frames/(\d{6})\.png$")
_API_RE = re.compile(r"^/api/(frame|labels|review)/(\d{1,7})$")
_STATIC_RE = re.compile(r"^/static/([A-Za-z0-9_-]+\.[a-z]{2,4})$")
_AUTO_PREFIX = "auto"


class _Refused(Exception):
    def __init__(self, status: HTTPStatus, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


REQUEST_TIMEOUT_S = 20.0


class LabelServer(ThreadingHTTPServer):
    """A ``ThreadingHTTPServer`` holding the dataset, the annotator's store and the static files."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address, dataset: LabelDataset, store: LabelStore, automatic_files=()):
        self.dataset = dataset
        self.store = store
        self.automatic_files = [Path(p) for p in automatic_files]
        self.static_files = {p.name: p.read_bytes() for p in sorted(STATIC_DIR.iterdir())
                             if p.is_file() and p.suffix in _CONTENT_TYPES}
        super().__init__(address, _Handler)
        host, port = self.server_address[:2]
        self.bound_host, self.port = host, port
        self.check_host = host in ("127.0.0.1", "::1")
        self.allowed_hosts = {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]")}

    @property
    def url(self) -> str:
        host = self.bound_host if ":" not in self.bound_host else f"[{self.bound_host}]"
        return f"http://{host}:{self.port}/"

    def server_close(self):
        super().server_close()
        self.store.close()


class _Handler(BaseHTTPRequestHandler):
    server: LabelServer
    server_version = "vsaa-label/1"
    # A request that stalls (e.g. a Content-Length larger than its body) frees its thread after this.
    timeout = REQUEST_TIMEOUT_S
    sys_version = ""
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):
        log.debug("%s %s", self.address_string(), format % args)

    # -- plumbing ---------------------------------------------------------------------------------
    def _send(self, status, body: bytes, content_type: str, extra=None):
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Cache-Control", "no-store")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status, obj):
        self._send(status, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _error(self, status: HTTPStatus, message: str):
        self._json(status, {"ok": False, "error": message})

    def _target(self) -> str:
        raw = self.path
        if not raw.startswith("/") or raw.startswith("//"):
            raise _Refused(HTTPStatus.FORBIDDEN, "absolute request targets are refused")
        path = raw.split("?", 1)[0].split("#", 1)[0]
        if "%" in path:
            raise _Refused(HTTPStatus.FORBIDDEN, "percent-encoded paths are refused")
        if ".." in path or "\\" in path or "//" in path or "\x00" in path:
            raise _Refused(HTTPStatus.FORBIDDEN, "path traversal is refused")
        if self.server.check_host:
            host = (self.headers.get("Host") or "").strip().lower()
            if host not in self.server.allowed_hosts:
                raise _Refused(HTTPStatus.FORBIDDEN, f"Host {host!r} is refused; use {self.server.url}")
        return path

    def _dispatch(self, method):
        try:
            path = self._target()
            if method in ("GET", "HEAD"):
                self._get(path)
            elif method == "PUT":
                self._put(path)
            else:
                raise _Refused(HTTPStatus.METHOD_NOT_ALLOWED, f"{method} is not allowed")
        except _Refused as exc:
            if method == "PUT" or method == "POST":
                self.close_connection = True
            self._error(exc.status, exc.message)
        except BrokenPipeError:
            pass

    def do_GET(self):
        self._dispatch("GET")

    def do_HEAD(self):
        self._dispatch("HEAD")

    def do_PUT(self):
        self._dispatch("PUT")

    def do_POST(self):
        self._dispatch("POST")

    def do_DELETE(self):
        self._dispatch("DELETE")

    # -- GET --------------------------------------------------------------------------------------
    def _get(self, path):
        srv = self.server
        if path in ("/", "/index.html"):
            return self._static("index.html")
        m = _STATIC_RE.match(path)
        if m:
            return self._static(m.group(1))
        m = _FRAME_RE.match(path)
        if m:
            frame = int(m.group(1))
            if not srv.dataset.has_frame(frame):
                raise _Refused(HTTPStatus.NOT_FOUND, f"frame {frame} is not in this dataset")
            real = srv.dataset.safe_frame_path(frame)
            if real is None:
                raise _Refused(HTTPStatus.FORBIDDEN, f"frame {frame} does not resolve inside the dataset")
            return self._send(HTTPStatus.OK, real.read_bytes(), "image/png",
                              {"Cache-Control": "private, max-age=3600"})
        if path == "/api/session":
            return self._json(HTTPStatus.OK, self._session())
        m = _API_RE.match(path)
        if m:
            kind, frame = m.group(1), int(m.group(2))
            if not srv.dataset.has_frame(frame):
                raise _Refused(HTTPStatus.NOT_FOUND, f"frame {frame} is not in this dataset")
            if kind == "frame":
                return self._json(HTTPStatus.OK, self._frame(frame, self._centre_query()))
            if kind == "labels":
                lab = srv.store.get(frame)
                return self._json(HTTPStatus.OK, {"ok": True, "label": lab.to_dict() if lab else None})
            if kind == "review":
                return self._json(HTTPStatus.OK, self._review(frame))
        raise _Refused(HTTPStatus.NOT_FOUND, "not found")

    def _static(self, name):
        body = self.server.static_files.get(name)
        if body is None:
            raise _Refused(HTTPStatus.NOT_FOUND, "not found")
        ctype = _CONTENT_TYPES[Path(name).suffix]
        extra = {}
        if name.endswith(".html"):
            extra["Content-Security-Policy"] = ("default-src 'self'; img-src 'self'; script-src 'self'; "
                                                "style-src 'self'; connect-src 'self'; frame-ancestors 'none'")
            extra["X-Frame-Options"] = "DENY"
        return self._send(HTTPStatus.OK, body, ctype, extra)

    def _session(self):
        srv = self.server
        labels = srv.store.snapshot()
        frames = []
        for f in srv.dataset.frames:
            lab = labels.get(f)
            frames.append({"frame": f, "done": bool(lab and lab.done),
                           "labelled": bool(lab and (lab.left.placed or lab.right.placed)),
                           "seconds_spent": lab.seconds_spent if lab else 0.0})
        resume = next((x["frame"] for x in frames if not x["done"]), frames[0]["frame"] if frames else None)
        done_secs = [labels[f].seconds_spent for f in labels if labels[f].done]
        return {"ok": True, "annotator": srv.store.annotator, "dataset": srv.dataset.name,
                "width_px": srv.dataset.width_px, "height_px": srv.dataset.height_px,
                "frames": frames, "resume_frame": resume,
                "seconds_spent_done": float(sum(done_secs))}

    def _centre_query(self):
        """(u, v) of ``?u=..&v=..`` (the annotator's click in the overview), or None."""
        from urllib.parse import parse_qs
        q = parse_qs(self.path.split("?", 1)[1]) if "?" in self.path else {}
        if not q:
            return None
        try:
            u, v = float(q["u"][0]), float(q["v"][0])
        except (KeyError, ValueError, IndexError):
            raise _Refused(HTTPStatus.BAD_REQUEST, "u, v: expected numbers (?u=..&v=..)") from None
        return u, v

    def _frame(self, frame, centre=None):
        srv = self.server
        lab = srv.store.get(frame)
        try:
            crop = srv.dataset.crop_window(frame, centre)
        except ValueError as exc:
            raise _Refused(HTTPStatus.BAD_REQUEST, str(exc)) from None
        return {"ok": True, "frame": frame, "image": f"/frames/{frame:06d}.png",
                "width_px": srv.dataset.width_px, "height_px": srv.dataset.height_px,
                "crop": crop.to_dict(),
                "label": lab.to_dict() if lab else None}

    def _review(self, frame):
        srv = self.server
        lab = srv.store.get(frame)
        if lab is None or not lab.done:
            raise _Refused(HTTPStatus.FORBIDDEN,
                           f"frame {frame}: review shows ground truth only after you mark the frame done")
        if not lab.decided:
            raise _Refused(HTTPStatus.FORBIDDEN,
                           f"frame {frame}: review shows ground truth only once both tips are placed or marked "
                           "out of frame")
        srv.store.mark_reviewed(frame)  # from now on, edits of this frame's label are recorded as such
        gt = srv.dataset.groundtruth_tips(frame)
        automatic = []
        sources = list(srv.automatic_files) + sorted(srv.store.dir.glob(f"{_AUTO_PREFIX}*.csv"))
        for p in sources:
            tips = _automatic_tips(p, frame)
            if tips is not None:
                automatic.append({"source": p.stem, "left": tips[0], "right": tips[1]})
        return {"ok": True, "frame": frame,
                "groundtruth": None if gt is None else {"left": {"u": gt[0][0], "v": gt[0][1]},
                                                        "right": {"u": gt[1][0], "v": gt[1][1]},
                                                        "left_visible": gt[2], "right_visible": gt[3]},
                "automatic": automatic}

    # -- PUT --------------------------------------------------------------------------------------
    def _put(self, path):
        srv = self.server
        m = _API_RE.match(path)
        if not m or m.group(1) != "labels":
            raise _Refused(HTTPStatus.NOT_FOUND, "not found")
        frame = int(m.group(2))
        if not srv.dataset.has_frame(frame):
            raise _Refused(HTTPStatus.NOT_FOUND, f"frame {frame} is not in this dataset")
        origin = self.headers.get("Origin")
        if origin is not None and srv.check_host and origin.rstrip("/") != f"http://{self.headers.get('Host')}":
            raise _Refused(HTTPStatus.FORBIDDEN, f"Origin {origin!r} is refused")
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise _Refused(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "Content-Type must be application/json")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            raise _Refused(HTTPStatus.LENGTH_REQUIRED, "Content-Length is required") from None
        if length < 0 or length > MAX_BODY_BYTES:
            raise _Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body over {MAX_BODY_BYTES} bytes")
        raw = self.rfile.read(length)
        try:
            obj = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
            raise _Refused(HTTPStatus.BAD_REQUEST, f"body: malformed JSON ({exc})") from None
        try:
            label = parse_label_payload(obj, frame=frame, width_px=srv.dataset.width_px,
                                        height_px=srv.dataset.height_px, annotator=srv.store.annotator)
        except ValueError as exc:
            raise _Refused(HTTPStatus.BAD_REQUEST, str(exc)) from None
        saved = srv.store.put(label)
        self._json(HTTPStatus.OK, {"ok": True, "label": saved.to_dict()})


def _automatic_tips(path: Path, frame: int):
    """Tips of ``frame`` from a ``vsaa wingtips`` CSV (``ok`` column) or a label CSV; None if absent."""
    import csv
    import math
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                if str(row.get("frame", "")).strip() != str(frame):
                    continue
                if "ok" in row and str(row["ok"]).strip().lower() not in ("true", "1"):
                    return None
                tips = []
                for side in ("left", "right"):
                    try:
                        u, v = float(row[f"{side}_u"]), float(row[f"{side}_v"])
                    except (KeyError, TypeError, ValueError):
                        u = v = math.nan
                    ok = math.isfinite(u) and math.isfinite(v)
                    tips.append({"u": u if ok else None, "v": v if ok else None, "state": "visible"})
                return tips
    except OSError:
        return None
    return None


def _reject_constant(name):
    raise ValueError(f"{name} is not allowed; expected a finite number")


def make_server(dataset_root, annotator: str, *, host: str = "127.0.0.1", port: int = 0,
                automatic=(), detections=None) -> LabelServer:
    """Open ``dataset_root`` for ``annotator`` and bind the server (``port=0`` picks a free port).

    ``automatic``: CSV files of automatic tips (``vsaa wingtips`` output or label CSVs) shown in review
    mode only; ``DIR/labels/auto*.csv`` are shown too. ``detections``: a ``vsaa detect`` file whose best
    declared detection centres each frame's crop (otherwise the annotator clicks the overview).

    Raises
    ------
    ValueError
        Bad dataset folder, bad annotator name, annotator already labelling this dataset, bad port.
    """
    validate_annotator(annotator)
    if not isinstance(port, int) or isinstance(port, bool) or not (0 <= port <= 65535):
        raise ValueError(f"--port: {port!r} is not allowed; expected 0-65535")
    for p in automatic:
        if not Path(p).is_file():
            raise ValueError(f"--automatic: {str(p)!r} is not a file")
    dataset = LabelDataset(dataset_root, detections=detections)
    store = LabelStore(dataset.root, annotator)
    try:
        return LabelServer((host, port), dataset, store, automatic)
    except OSError as exc:
        store.close()
        raise ValueError(f"--host/--port: cannot bind {host}:{port} ({exc.strerror})") from None


def serve_in_thread(server: LabelServer) -> threading.Thread:
    """Run ``server.serve_forever`` in a daemon thread (tests, notebooks)."""
    t = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, name="labeltool",
                         daemon=True)
    t.start()
    return t
