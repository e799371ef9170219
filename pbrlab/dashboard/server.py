"""Serve the dashboard on loopback with uvicorn: in the foreground (the CLI) or in a background thread (tests)."""

from __future__ import annotations

import ipaddress
import socket
import threading
from pathlib import Path

import uvicorn

from .app import POLL_S, create_app

START_TIMEOUT_S = 10.0
"""How long :func:`start_dashboard` waits for the server to listen [s]."""


def _loopback_socket(host: str, port: int) -> socket.socket:
    """A socket bound to ``host:port`` (port 0: a free one); ValueError unless ``host`` is a loopback address."""
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ValueError(f"host = {host!r} is not allowed; the dashboard serves on loopback only "
                         "(127.0.0.1, ::1, localhost)")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"port = {port!r} is not allowed; allowed: 0 (a free port) to 65535")
    host = "127.0.0.1" if host == "localhost" else host
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    sock.listen(128)
    sock.setblocking(False)
    return sock


class _Server(uvicorn.Server):
    """A uvicorn server that also ends the open event streams when asked to exit (Ctrl-C, :meth:`stop`)."""

    def __init__(self, config: uvicorn.Config, stop: threading.Event) -> None:
        super().__init__(config)
        self.stop_streams = stop

    def handle_exit(self, sig: int, frame: object) -> None:
        self.stop_streams.set()
        super().handle_exit(sig, frame)


class RunningDashboard:
    """A dashboard served from a background thread; :meth:`stop` ends it (also on leaving a ``with`` block).

    Made by :func:`start_dashboard`.

    Parameters
    ----------
    server : uvicorn.Server
        The server (not yet running).
    sock : socket.socket
        Its listening socket, bound to a loopback address.
    url : str
        The page's address, e.g. ``http://127.0.0.1:8765/``.
    """

    def __init__(self, server: _Server, sock: socket.socket, url: str) -> None:
        self._server, self._sock, self.url = server, sock, url
        self._thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="pbrlab-dashboard",
                                        daemon=True)

    def _start(self) -> None:
        self._thread.start()
        deadline = threading.Event()
        for _ in range(int(START_TIMEOUT_S / 0.02)):
            if self._server.started or not self._thread.is_alive():
                break
            deadline.wait(0.02)
        if not self._server.started:
            self.stop()
            raise RuntimeError(f"the dashboard did not start within {START_TIMEOUT_S} s")

    def stop(self, timeout: float = 10.0) -> None:
        """Stop serving (the open streams end within one poll) and wait for the server's thread to end.

        Parameters
        ----------
        timeout : float
            Longest wait for the thread [s], >= 0; the socket is closed after it either way.
        """
        self._server.stop_streams.set()
        self._server.should_exit = True
        self._thread.join(timeout)
        self._sock.close()

    def __enter__(self) -> RunningDashboard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _build(db: str | Path, host: str, port: int, allow_writes: bool, password_hash: str | None,
           endpoint: str | None, poll: float) -> tuple[_Server, socket.socket, str]:
    stop = threading.Event()
    app = create_app(db, allow_writes=allow_writes, password_hash=password_hash, endpoint=endpoint, stop=stop,
                     poll=poll)
    sock = _loopback_socket(host, port)
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else ("127.0.0.1" if host == "localhost" else host)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off", timeout_graceful_shutdown=2,
                            server_header=False)
    return _Server(config, stop), sock, f"http://{shown}:{bound}/"


def start_dashboard(db: str | Path, *, host: str = "127.0.0.1", port: int = 0, allow_writes: bool = False,
                    password_hash: str | None = None, endpoint: str | None = None,
                    poll: float = POLL_S) -> RunningDashboard:
    """Serve the dashboard of ``db`` from a background thread; return once it listens.

    Parameters
    ----------
    db : str or Path
        The run's historian file (a runtime may be writing it).
    host : str
        A loopback address: ``"127.0.0.1"``, ``"::1"`` or ``"localhost"``.
    port : int
        The TCP port [-]; 0 takes a free one (see ``url``).
    allow_writes : bool
        Accept mode and reference requests (with the password).
    password_hash : str, optional
        :func:`pbrlab.dashboard.hash_password` of the write password (needed with ``allow_writes``).
    endpoint : str, optional
        The OPC UA endpoint of the reactor the running controller drives, shown on the page.
    poll : float
        How often the page's stream reads the file [s].

    Returns
    -------
    RunningDashboard
        Its ``url``; call ``stop()`` (or use it in a ``with`` block) to end it.
    """
    server, sock, url = _build(db, host, port, allow_writes, password_hash, endpoint, poll)
    running = RunningDashboard(server, sock, url)
    running._start()
    return running


def serve_dashboard(db: str | Path, *, host: str = "127.0.0.1", port: int = 0, allow_writes: bool = False,
                    password_hash: str | None = None, endpoint: str | None = None, poll: float = POLL_S,
                    announce=print) -> None:
    """Serve the live dashboard of the historian ``db`` on loopback until interrupted (Ctrl-C).

    Parameters
    ----------
    db : str or Path
        The run's historian file (a runtime may be writing it).
    host : str
        A loopback address: ``"127.0.0.1"``, ``"::1"`` or ``"localhost"``.
    port : int
        The TCP port [-]; 0 takes a free one (the address is announced).
    allow_writes : bool
        Accept mode and reference requests (with the password); they are inserted into the
        ``requests`` table of ``db`` for the runtime to apply and audit. Read-only by default.
    password_hash : str, optional
        :func:`pbrlab.dashboard.hash_password` of the write password (needed with ``allow_writes``).
    endpoint : str, optional
        The OPC UA endpoint of the reactor the running controller drives, shown on the page.
    poll : float
        How often the page's stream reads the file [s].
    announce : callable
        Called once with one line giving the page's address.

    Raises
    ------
    ValueError
        One line: a missing file or not a historian, a non-loopback host, a port in use, writes
        without a password.
    """
    server, sock, url = _build(db, host, port, allow_writes, password_hash, endpoint, poll)
    mode = "read-write (password required)" if allow_writes else "read-only"
    announce(f"pbrlab dashboard of {str(Path(db))!r} at {url} ({mode}); Ctrl-C stops it")
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
