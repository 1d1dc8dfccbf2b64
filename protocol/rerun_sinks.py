"""Rerun sinks shared by the simulator and the ground station: the ``--rerun`` specs and the stream.

A process logs into one non-global recording stream (application id :data:`APP_ID`, the
run's recording id from :func:`new_recording_id`) with every sink it was given attached
(:func:`open_stream`, :func:`close_stream`). How the two processes' saved parts become one
file is :mod:`protocol.rerun_merge`.

Sink specs (the ``--rerun SINK`` flag, repeatable and combinable):

- ``spawn``: start a local native viewer (gRPC port 9876) and stream to it. Without a
  display (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``) this is skipped with a notice,
  because ``rr.spawn`` would wait for a viewer that can never start.
- ``connect`` or ``connect=URL``: stream to a running viewer; default
  :data:`DEFAULT_CONNECT_URL`. URL schemes: ``rerun://``, ``rerun+http://``,
  ``rerun+https://``; the path must be ``/proxy``. If nothing listens there within
  ``connect_wait_s`` (2 s) the sink is skipped with a notice: rerun's gRPC sink would
  otherwise stall the process for seconds at start and at exit and then drop everything
  (``docs/results/design-notes.md``).
- ``save=PATH.rrd``: write a recording file (with footer).
- ``serve`` or ``serve=GRPC_PORT[:WEB_PORT]``: host a gRPC server bound to 127.0.0.1
  (default port :data:`DEFAULT_SERVE_GRPC_PORT`, so it does not clash with a native viewer
  on 9876) and a web viewer for a browser (default port 9090). Note: rerun's static web
  server binds 0.0.0.0 (no bind option in rerun-sdk 0.41); the data server is loopback only.

This module is I/O glue (sockets, files, the viewer process); nothing in the pure core uses it.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import time
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

__all__ = [
    "APP_ID",
    "DEFAULT_CONNECT_URL",
    "DEFAULT_SERVE_GRPC_PORT",
    "DEFAULT_SERVE_WEB_PORT",
    "DEFAULT_SPAWN_PORT",
    "OpenedStream",
    "RerunSinkError",
    "SinkSpec",
    "close_stream",
    "has_display",
    "new_recording_id",
    "open_stream",
    "parse_sink_spec",
    "parse_sink_specs",
    "rerun_cli_binary",
    "viewer_listening",
]

log = logging.getLogger(__name__)

#: Application id shared by the simulator and the planner.
APP_ID = "cotrack"
DEFAULT_SPAWN_PORT = 9876
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
DEFAULT_SERVE_GRPC_PORT = 9877
DEFAULT_SERVE_WEB_PORT = 9090

SinkKind = Literal["spawn", "connect", "save", "serve"]
_SCHEMES = ("rerun", "rerun+http", "rerun+https")


class RerunSinkError(ValueError):
    """A ``--rerun`` sink spec that cannot be used; the message says why and what is valid."""


@dataclass(frozen=True)
class SinkSpec:
    """One parsed ``--rerun`` sink.

    Attributes:
        kind: ``spawn``, ``connect``, ``save`` or ``serve``.
        url: viewer URL for ``connect``.
        path: output file for ``save``.
        grpc_port: port of the spawned viewer (``spawn``) or the hosted server (``serve``).
        web_port: web viewer port (``serve``).
    """

    kind: SinkKind
    url: str | None = None
    path: Path | None = None
    grpc_port: int | None = None
    web_port: int | None = None


_USAGE = "valid sinks: spawn | connect[=URL] | save=PATH.rrd | serve[=GRPC_PORT[:WEB_PORT]]"


def _port(text: str, spec: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise RerunSinkError(f"--rerun {spec!r}: port {text!r} is not an integer") from None
    if not 1 <= port <= 65535:
        raise RerunSinkError(f"--rerun {spec!r}: port {port} out of range 1-65535")
    return port


def parse_sink_spec(spec: str) -> SinkSpec:
    """Parse one ``--rerun`` value.

    Raises:
        RerunSinkError: unknown kind, missing/extra argument, bad URL, port or file name.
    """
    text = spec.strip()
    kind, sep, arg = text.partition("=")
    kind = kind.strip().lower()
    arg = arg.strip()
    if kind == "spawn":
        if sep:
            raise RerunSinkError(f"--rerun {spec!r}: 'spawn' takes no argument; {_USAGE}")
        return SinkSpec("spawn", grpc_port=DEFAULT_SPAWN_PORT)
    if kind == "connect":
        if not sep:
            return SinkSpec("connect", url=DEFAULT_CONNECT_URL)
        parts = urlsplit(arg)
        if parts.scheme not in _SCHEMES or not parts.hostname:
            raise RerunSinkError(
                f"--rerun {spec!r}: expected a URL like {DEFAULT_CONNECT_URL} "
                f"(schemes: {', '.join(s + '://' for s in _SCHEMES)})"
            )
        try:
            parts.port  # noqa: B018 - raises ValueError on a bad port
        except ValueError:
            raise RerunSinkError(f"--rerun {spec!r}: bad port in URL") from None
        if parts.path.rstrip("/") != "/proxy":
            raise RerunSinkError(f"--rerun {spec!r}: the URL path must be /proxy")
        return SinkSpec("connect", url=arg)
    if kind == "save":
        if not arg:
            raise RerunSinkError(f"--rerun {spec!r}: 'save' needs a file: save=PATH.rrd")
        path = Path(arg)
        if path.suffix != ".rrd":
            raise RerunSinkError(f"--rerun {spec!r}: the file name must end in .rrd")
        if path.exists() and path.is_dir():
            raise RerunSinkError(f"--rerun {spec!r}: {path} is a directory")
        return SinkSpec("save", path=path)
    if kind == "serve":
        grpc_port, web_port = DEFAULT_SERVE_GRPC_PORT, DEFAULT_SERVE_WEB_PORT
        if sep:
            g, colon, w = arg.partition(":")
            if not g:
                raise RerunSinkError(f"--rerun {spec!r}: expected serve=GRPC_PORT[:WEB_PORT]")
            grpc_port = _port(g, spec)
            if colon:
                web_port = _port(w, spec)
            if grpc_port == web_port:
                raise RerunSinkError(f"--rerun {spec!r}: gRPC and web ports must differ")
        return SinkSpec("serve", grpc_port=grpc_port, web_port=web_port)
    raise RerunSinkError(f"--rerun {spec!r}: unknown sink {kind!r}; {_USAGE}")


def parse_sink_specs(specs: Iterable[str | SinkSpec]) -> tuple[SinkSpec, ...]:
    """Parse several ``--rerun`` values (already-parsed :class:`SinkSpec` pass through).

    Exact duplicates are dropped; two sinks that would bind or write the same thing raise.

    Raises:
        RerunSinkError: a bad spec, two ``serve``/``spawn`` sinks, or the same file twice.
    """
    out: list[SinkSpec] = []
    for s in specs:
        sink = s if isinstance(s, SinkSpec) else parse_sink_spec(s)
        if sink in out:
            continue
        if sink.kind in ("spawn", "serve") and any(o.kind == sink.kind for o in out):
            raise RerunSinkError(f"--rerun: only one '{sink.kind}' sink per process")
        if sink.kind == "save" and any(
            o.kind == "save" and o.path is not None and sink.path is not None
            and o.path.resolve() == sink.path.resolve() for o in out
        ):
            raise RerunSinkError(f"--rerun: {sink.path} given twice")
        out.append(sink)
    ports = [o.grpc_port for o in out if o.kind in ("spawn", "serve")]
    if len(ports) != len(set(ports)):
        raise RerunSinkError("--rerun: 'spawn' and 'serve' would use the same gRPC port")
    return tuple(out)


def has_display(env: Mapping[str, str] | None = None) -> bool:
    """True when a native viewer window can open (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    e = os.environ if env is None else env
    return bool(e.get("DISPLAY") or e.get("WAYLAND_DISPLAY"))


def new_recording_id() -> str:
    """A fresh recording id for one run (give the same one to the simulator and the planner)."""
    return f"cotrack-{uuid.uuid4().hex[:16]}"


class _Stream:
    """A ``rr.RecordingStream`` whose ``log`` applies this stream's strictness.

    rerun-sdk 0.41 has strict mode per ``log`` call or globally, not per stream; this keeps
    it per stream (tests make mistakes raise without touching the global setting).
    """

    def __init__(self, stream: Any, strict: bool) -> None:
        self._stream = stream
        self._strict = strict

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        self._stream.log(entity_path, entity, *extra, static=static, strict=self._strict)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@dataclass
class OpenedStream:
    """A recording stream with its sinks attached.

    Attributes:
        stream: the non-global ``rr.RecordingStream`` (wrapped: ``log`` honours ``strict``),
            or None when every requested sink was skipped (logging disabled).
        notices: user-facing lines for the app to print (viewer URL, skipped spawn...).
        web_url: the browser URL of the ``serve`` sink, if any.
        files: the ``save`` files.
    """

    stream: Any
    notices: list[str] = field(default_factory=list)
    web_url: str | None = None
    files: tuple[Path, ...] = ()


def viewer_listening(url: str, *, wait_s: float = 0.0, probe_timeout_s: float = 0.3) -> bool:
    """True if something accepts TCP connections at the host/port of a rerun gRPC URL.

    Polls for up to ``wait_s`` seconds (0: a single probe).
    """
    parts = urlsplit(url)
    host = parts.hostname or "127.0.0.1"
    port = parts.port or (443 if parts.scheme == "rerun+https" else DEFAULT_SPAWN_PORT)
    deadline = time.monotonic() + max(0.0, wait_s)
    while True:
        try:
            with socket.create_connection((host, port), timeout=probe_timeout_s):
                return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.1)


def rerun_cli_binary() -> Path:
    """The real ``rerun`` executable bundled with rerun-sdk (not the Python shim).

    Raises:
        FileNotFoundError: neither the bundled binary nor a ``rerun`` on PATH exists.
    """
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return exe
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found:
        return Path(found)
    raise FileNotFoundError("the rerun CLI is not installed (pip install rerun-sdk)")


def open_stream(
    specs: Sequence[str | SinkSpec],
    recording_id: str,
    *,
    blueprint: Any = None,
    strict: bool = False,
    env: Mapping[str, str] | None = None,
    connect_wait_s: float = 2.0,
) -> OpenedStream | None:
    """Create a non-global recording stream for :data:`APP_ID` with every sink at once.

    Args:
        specs: ``--rerun`` values or parsed specs.
        recording_id: shared by both processes of the run.
        blueprint: default blueprint sent with the recording (or None).
        strict: make logging mistakes raise (tests).
        env: environment used for the display check (default ``os.environ``).
        connect_wait_s: how long a ``connect`` sink waits for its viewer to listen
            (a viewer being spawned by the other process); then it is skipped.

    Returns:
        None when ``specs`` is empty; otherwise the stream and its notices, where
        ``stream`` is None if no sink was usable (e.g. only ``spawn`` without a display).

    Raises:
        RerunSinkError: a bad spec, or a sink that cannot be opened (port in use...).
    """
    sinks_spec = parse_sink_specs(specs)
    if not sinks_spec:
        return None
    import rerun as rr

    notices: list[str] = []
    sinks: list[Any] = []
    files: list[Path] = []
    web: tuple[str, int] | None = None
    raw = rr.RecordingStream(APP_ID, recording_id=recording_id, make_default=False)
    for s in sinks_spec:
        if s.kind == "spawn":
            assert s.grpc_port is not None
            if not has_display(env):
                notices.append("rerun: no display (DISPLAY/WAYLAND_DISPLAY unset): not starting a "
                               "viewer; use --rerun serve (browser) or --rerun save=PATH.rrd")
                continue
            spawn_url = f"rerun+http://127.0.0.1:{s.grpc_port}/proxy"
            if not viewer_listening(spawn_url):  # a viewer already there (the other process's) is reused
                # Start the viewer only (connect=False); the GrpcSink below streams to it. The
                # bundled binary is used because the venv's bin may not be on PATH.
                try:
                    rr.spawn(port=s.grpc_port, connect=False, executable_path=str(rerun_cli_binary()),
                             recording=raw)
                except (RuntimeError, FileNotFoundError) as exc:
                    raise RerunSinkError(f"--rerun spawn: cannot start the viewer: {exc}") from exc
            if viewer_listening(spawn_url, wait_s=1.0):
                sinks.append(rr.GrpcSink(spawn_url))
                notices.append(f"rerun: viewer at {spawn_url}")
            else:
                notices.append("rerun: the spawned viewer did not start (see its error above); going on "
                               "without it")
        elif s.kind == "connect":
            assert s.url is not None
            if viewer_listening(s.url, wait_s=connect_wait_s):
                sinks.append(rr.GrpcSink(s.url))
                notices.append(f"rerun: streaming to the viewer at {s.url}")
            else:
                # rerun's GrpcSink would block set_sinks and disconnect for seconds, then drop the data.
                notices.append(f"rerun: no viewer listening at {s.url}: 'connect' skipped (start `rerun` "
                               "first, or use --rerun serve / save=PATH.rrd)")
        elif s.kind == "save":
            assert s.path is not None
            if s.path.parent != Path(""):
                s.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(s.path)))
            files.append(s.path)
        elif s.kind == "serve":
            assert s.grpc_port is not None and s.web_port is not None
            sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=s.grpc_port))
            web = (f"rerun+http://127.0.0.1:{s.grpc_port}/proxy", s.web_port)
    if not sinks:
        for n in notices:
            log.warning("%s", n)
        return OpenedStream(None, notices)
    stream = _Stream(raw, strict)
    try:
        stream.set_sinks(*sinks, default_blueprint=blueprint)
    except (ValueError, RuntimeError) as exc:
        raise RerunSinkError(f"--rerun: cannot open sinks: {exc}") from exc
    web_url = None
    if web is not None:
        grpc_url, web_port = web
        try:
            rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
        except RuntimeError as exc:
            stream.disconnect()
            raise RerunSinkError(f"--rerun serve: cannot start the web viewer on port {web_port}: {exc}") from exc
        from urllib.parse import quote

        web_url = f"http://127.0.0.1:{web_port}/?url={quote(grpc_url, safe='')}"
        notices.append(f"rerun: web viewer at {web_url}")
    for n in notices:
        log.info("%s", n)
    return OpenedStream(stream, notices, web_url, tuple(files))


def close_stream(stream: Any, flush_timeout_s: float = 3.0) -> None:
    """Flush (bounded) and disconnect every sink; never raises.

    A ``connect`` sink whose viewer never answered makes ``flush`` fail after a few
    seconds ("gRPC has been unable to connect"); that is logged and the file sinks are
    still closed with their footer.
    """
    try:
        stream.flush(timeout_sec=flush_timeout_s)
    except Exception as exc:  # the SDK raises RuntimeError for unreachable gRPC sinks
        log.warning("rerun: could not flush every sink: %s", exc)
    try:
        stream.disconnect()
    except Exception as exc:
        log.warning("rerun: error while closing the recording: %s", exc)
