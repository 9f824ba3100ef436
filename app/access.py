"""Who may use the workbench: the Host, Origin and token checks of both its ports.

The page server (panel/bokeh on ``PORT``: the page, its websocket, ``/exports/``) and the
3-D view (viser on ``PORT + 1``: its page and websocket) answer a request only if

* its ``Host`` names this server: a loopback name, the bound address, this machine's host
  name, or an IP literal, with the port of one of the two servers (a DNS-rebinding page
  sends its own domain name as ``Host``, never an IP literal);
* its ``Origin``, when a browser sends one, is such a host on one of the two ports (another
  site's page may not open the websockets or read ``/exports/``);
* with a bind to anything but loopback, it carries the token: ``?token=...`` in the URL
  (the page answers with a cookie and a redirect to the URL without it), the cookie
  ``solidsph_token`` (sent by the browser to both ports: cookies ignore the port) or
  ``Authorization: Bearer ...``.

A refused request gets ``403 Forbidden`` and a one-line reason. `install_tornado` puts the
check in front of every route of the page server, `guard_viser` in front of viser's
websocket server while the view starts (viser has no hook of its own).
"""

from __future__ import annotations

import contextlib
import hmac
import http
import ipaddress
import secrets
import socket
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlencode, urlsplit

COOKIE = "solidsph_token"
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})


def is_loopback(host: str) -> bool:
    """Whether binding to ``host`` keeps the server on this machine (127.0.0.0/8, ::1,
    ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh random token (128 bits, hexadecimal: URL-safe, and never starting with "-", which
    a command line such as ``--token -x...`` would take for an option)."""
    return secrets.token_hex(16)


def _split_host(value: str) -> tuple[str, int | None]:
    """``"name:8080"`` / ``"[::1]:8080"`` / ``"name"`` -> ``(name, port or None)``."""
    value = value.strip().lower()
    if value.startswith("["):
        name, _, rest = value[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    else:
        name, _, port = value.rpartition(":") if value.count(":") == 1 else (value, "", "")
    return name, (int(port) if port.isdigit() else None)


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


class Access:
    """The checks for a workbench bound to ``host`` on ``ports`` (page and 3-D view).

    Parameters
    ----------
    host : str
        The bind address (``127.0.0.1``, ``0.0.0.0``, a name or an address of this machine).
    ports : iterable of int
        The page's and the 3-D view's ports (both accepted in Host and Origin).
    token : str, optional
        Required on every request when given; `for_bind` gives one for a non-loopback bind.
    """

    def __init__(self, host: str, ports, token: str | None = None):
        self.host = host
        self.ports = {int(p) for p in ports}
        self.token = token
        names = set(LOOPBACK_NAMES) | {host.lower().strip("[]")}
        if not is_loopback(host):
            with contextlib.suppress(OSError):
                names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        self.names = names - {"", "0.0.0.0", "::"}

    @classmethod
    def for_bind(cls, host: str, ports, token: str | None = None) -> Access:
        """The checks for a bind: a token is generated for a non-loopback ``host`` if none
        is given (loopback: a given token is still enforced)."""
        if token is None and not is_loopback(host):
            token = new_token()
        return cls(host, ports, token)

    def add_port(self, port: int) -> None:
        """Accept ``port`` too (viser may take the next free port)."""
        self.ports.add(int(port))

    # ------------------------------------------------------------------ checks
    def host_ok(self, value: str | None) -> bool:
        """A ``Host`` header naming this server on one of its ports."""
        if not value:
            return False
        name, port = _split_host(value)
        return (port is None or port in self.ports) and (name in self.names or _is_ip(name))

    def origin_ok(self, origin: str | None) -> bool:
        """No ``Origin`` (not a browser's cross-origin request), or one of this server's."""
        if origin is None:
            return True
        parts = urlsplit(origin.strip().lower())
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False  # "null" (a sandboxed or file: page) included
        return self.host_ok(parts.netloc) and _split_host(parts.netloc)[1] is not None

    def token_given(self, query: str, cookie_header: str | None,
                    authorization: str | None) -> str | None:
        """Where the request carries the right token: ``"query"``, ``"cookie"``,
        ``"header"``, or None."""
        if self.token is None:
            return "none needed"
        given = parse_qs(query or "").get("token", [])
        if any(hmac.compare_digest(t.encode(), self.token.encode()) for t in given):
            return "query"
        if cookie_header:
            c = SimpleCookie()
            with contextlib.suppress(Exception):
                c.load(cookie_header)
            if COOKIE in c and hmac.compare_digest(c[COOKIE].value.encode(),
                                                   self.token.encode()):
                return "cookie"
        if authorization and authorization.startswith("Bearer ") and hmac.compare_digest(
                authorization[7:].strip().encode(), self.token.encode()):
            return "header"
        return None

    def refusal(self, host: str | None, origin: str | None, query: str,
                cookie_header: str | None, authorization: str | None) -> str | None:
        """Why a request is refused (one line), or None."""
        if not self.host_ok(host):
            return (f"refused: Host {host!r} is not this workbench (allowed: "
                    f"{', '.join(sorted(self.names))} or an IP address, port "
                    f"{' or '.join(map(str, sorted(self.ports)))})")
        if not self.origin_ok(origin):
            return f"refused: Origin {origin!r} is not this workbench"
        if self.token_given(query, cookie_header, authorization) is None:
            return ("refused: this workbench needs its token (open the URL with ?token=... "
                    "that 'solidsph serve' printed)")
        return None


# ----------------------------------------------------------------------------- tornado
_TORNADO_GUARDS: dict[int, Access] = {}


def _local_port(request) -> int | None:
    with contextlib.suppress(Exception):
        return int(request.connection.stream.socket.getsockname()[1])
    return None


def install_tornado(access: Access, port: int) -> None:
    """Check every request that the bokeh server listening on ``port`` receives (page,
    websocket, static files, ``/exports/``) with ``access``, from the first one on: the
    check sits in `BokehTornado.find_handler` (patched once for the process) and is looked
    up by the port the request came in on."""
    from bokeh.server.tornado import BokehTornado
    from tornado.web import RequestHandler

    _TORNADO_GUARDS[int(port)] = access
    if getattr(BokehTornado, "_solidsph_guarded", False):
        return

    class Refused(RequestHandler):
        def initialize(self, reason):
            self.reason = reason

        def prepare(self):
            self.set_status(http.HTTPStatus.FORBIDDEN)
            self.set_header("Content-Type", "text/plain; charset=utf-8")
            self.finish(self.reason + "\n")

    class TokenCookie(RequestHandler):
        """The token came in the URL: keep it as a cookie, go on without it in the URL."""

        def initialize(self, token):
            self.token = token

        def prepare(self):
            self.set_cookie(COOKIE, self.token, httponly=True, samesite="Strict")
            q = {k: v for k, v in parse_qs(self.request.query).items() if k != "token"}
            self.redirect(self.request.path + (f"?{urlencode(q, doseq=True)}" if q else ""))

    real = BokehTornado.find_handler

    def find_handler(self, request, **kwargs):
        guard = _TORNADO_GUARDS.get(_local_port(request))
        if guard is not None:
            why = guard.refusal(request.host, request.headers.get("Origin"), request.query,
                                request.headers.get("Cookie"),
                                request.headers.get("Authorization"))
            if why is not None:
                return self.get_handler_delegate(request, Refused, {"reason": why})
            if (guard.token_given(request.query, None, None) == "query"
                    and request.method == "GET"
                    and request.headers.get("Upgrade", "").lower() != "websocket"):
                return self.get_handler_delegate(request, TokenCookie, {"token": guard.token})
        return real(self, request, **kwargs)

    BokehTornado.find_handler = find_handler
    BokehTornado._solidsph_guarded = True


def uninstall_tornado(port: int) -> None:
    """Forget the check of ``port`` (the server stopped)."""
    _TORNADO_GUARDS.pop(int(port), None)


# ----------------------------------------------------------------------------- viser
@contextlib.contextmanager
def guard_viser(access: Access):
    """Within the block, a websocket server that viser starts checks every request (its
    HTTP files and its websocket) with ``access``, and its port is added to
    ``access.ports``. viser starts its server (``websockets.asyncio.server.serve``) in a
    thread and waits for it inside ``ViserServer(...)``, so constructing the viewer inside
    this block is enough."""
    import websockets.asyncio.server as ws_server

    real = ws_server.serve

    def serve(handler, host=None, port=None, *args, process_request=None, **kw):
        if port is not None:
            access.add_port(port)

        def checked(connection, request):
            path, _, query = request.path.partition("?")
            h = request.headers
            why = access.refusal(h.get("Host"), h.get("Origin"), query, h.get("Cookie"),
                                 h.get("Authorization"))
            if why is not None:
                return connection.respond(http.HTTPStatus.FORBIDDEN, why + "\n")
            return process_request(connection, request) if process_request else None

        return real(handler, host, port, *args, process_request=checked, **kw)

    ws_server.serve = serve
    try:
        yield
    finally:
        ws_server.serve = real
