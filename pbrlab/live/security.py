"""Security of the live link: lab certificates, the server's policy and users, the client's credentials.

When security is configured the virtual reactor offers one endpoint only, Basic256Sha256 with
SignAndEncrypt; a client must present a certificate found in the server's trusted directory, and may
log in with a user name and password from the users file (salted scrypt hashes, never the password)
to write, or anonymously to read only. asyncua gives the user name "admin" administrator rights by
default; here no login is ever an administrator (``allow_remote_admin`` is off and every user has the
User role). No password is ever logged.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import ipaddress
import logging
import os
import re
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asyncua import ua
from asyncua.crypto import security_policies, uacrypto
from asyncua.crypto.permission_rules import USER_TYPES, PermissionRuleset, User, UserRole
from asyncua.crypto.truststore import TrustStore
from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

from ..checks import show
from ..io import TomlSyntaxError, read_toml, replace_atomically

log = logging.getLogger("pbrlab.live")

SERVER_URI = "urn:pbrlab:virtual-reactor:server"
"""Application URI of the virtual reactor (in its certificate's subject alternative names)."""
CLIENT_URI = "urn:pbrlab:live:client"
"""Default application URI of a pbrlab client."""
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}


def hash_password(password: str, *, salt: bytes | None = None) -> str:
    """A salted scrypt hash of ``password``, as stored in a users file.

    Parameters
    ----------
    password : str
        The password (UTF-8 encoded before hashing).
    salt : bytes, optional
        The salt; None (the default): 16 random bytes. Give one only to reproduce a hash.

    Returns
    -------
    str
        ``scrypt$n$r$p$salt$hash`` (salt and hash in base64).
    """
    salt = salt if salt is not None else secrets.token_bytes(16)
    dk = hashlib.scrypt(password.encode("utf-8"), salt=salt, dklen=32, **_SCRYPT)
    b64 = base64.b64encode
    return f"scrypt${_SCRYPT['n']}${_SCRYPT['r']}${_SCRYPT['p']}${b64(salt).decode()}${b64(dk).decode()}"


def verify_password(password: str, stored: str) -> bool:
    """Whether ``password`` matches a hash made by :func:`hash_password` (constant-time comparison).

    Parameters
    ----------
    password : str
        The password to check.
    stored : str
        The stored hash, ``scrypt$n$r$p$salt$hash``.

    Returns
    -------
    bool
        True on a match; False otherwise, also for a malformed ``stored``.
    """
    try:
        scheme, n, r, p, salt, dk = stored.split("$")
        if scheme != "scrypt":
            return False
        got = hashlib.scrypt(password.encode("utf-8"), salt=base64.b64decode(salt), n=int(n), r=int(r), p=int(p),
                             dklen=len(base64.b64decode(dk)))
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(got, base64.b64decode(dk))


def write_users(path: str | Path, users: Mapping[str, str]) -> Path:
    """Write a users file (TOML ``[users] "name" = "hash"``), atomically, with mode 0600.

    Parameters
    ----------
    path : str or Path
        The file to write (its folder is created; an existing file is replaced).
    users : mapping of str to str
        ``{user name: password}``; a name is letters, digits, ``-``, ``_`` or ``.``. Only salted scrypt
        hashes (:func:`hash_password`) are written.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        A user name with other characters (nothing is written).
    """
    lines = ["# pbrlab live users: salted scrypt hashes (never the passwords)", "[users]"]
    for name, password in users.items():
        if not name or not name.replace("-", "").replace("_", "").replace(".", "").isalnum():
            raise ValueError(f"user name must be letters, digits, '-', '_' or '.', got {name!r}")
        lines.append(f'"{name}" = "{hash_password(password)}"')
    return _atomic(Path(path), ("\n".join(lines) + "\n").encode(), 0o600)


def load_users(path: str | Path) -> dict[str, str]:
    """The users of a users file made by :func:`write_users`.

    Parameters
    ----------
    path : str or Path
        The users file.

    Returns
    -------
    dict of str to str
        ``{user name: scrypt hash}``.

    Raises
    ------
    ValueError
        One line when the file is missing, not TOML, or has no ``[users]`` table of scrypt hashes.
    """
    p = Path(path)
    try:
        data = read_toml(p, "users file")
    except TomlSyntaxError as e:
        raise ValueError(f"{p.name}: not valid TOML: {e.detail}") from None
    users = data.get("users")
    if not isinstance(users, dict) or not all(isinstance(v, str) and v.startswith("scrypt$") for v in users.values()):
        raise ValueError(f"{p.name}: needs a [users] table of name = \"scrypt$...\" hashes")
    return dict(users)


def _atomic(path: Path, data: bytes, mode: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return replace_atomically(path, lambda tmp: Path(tmp).write_bytes(data), mode=mode)


_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?")
_HOST_RULE = ("a DNS name (dot-separated labels of 1 to 63 ASCII letters, digits or '-', not starting or ending "
              "with '-', the last not all digits; 253 characters at most; an international name in its xn-- form) "
              "or an IP address")


def check_host(name: str, host: Any) -> str:
    """``host`` if it is a DNS name or an IP address; ValueError naming ``name`` and the rule otherwise.

    Parameters
    ----------
    name : str
        What the value is, first in the message (``"host"``, ``"endpoint host"``).
    host : str
        A DNS name (``plc.lab``, ``localhost``) or an IPv4 / IPv6 address (``[::1]`` brackets allowed).

    Returns
    -------
    str
        ``host`` unchanged.

    Examples
    --------
    >>> check_host("host", "plc-1.lab"), check_host("host", "::1")
    ('plc-1.lab', '::1')
    >>> check_host("host", "999.1.1.1")
    Traceback (most recent call last):
    ...
    ValueError: host must be a DNS name (dot-separated labels ...) or an IP address, got '999.1.1.1'
    """
    if isinstance(host, str):
        bare = host[1:-1] if host.startswith("[") and host.endswith("]") else host
        try:
            ipaddress.ip_address(bare)
            return host
        except ValueError:
            pass
        labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
        if (0 < len(host) <= 253 and all(_LABEL.fullmatch(lb) for lb in labels) and not labels[-1].isdigit()):
            return host
    raise ValueError(f"{name} must be {_HOST_RULE}, got {show(host)}")


def make_certificate(directory: str | Path, name: str, *, application_uri: str, client: bool = False,
                     hosts: tuple[str, ...] = ("localhost", "127.0.0.1"), days: int = 3650) -> tuple[Path, Path]:
    """Make a self-signed certificate and key pair for a lab (the backend of ``pbrlab live certs``).

    Parameters
    ----------
    directory : path
        Where ``NAME-cert.der`` and ``NAME-key.pem`` (mode 0600) are written (atomically).
    name : str
        Common name and file stem.
    application_uri : str
        The application URI (put in the subject alternative names, as OPC UA requires).
    client : bool
        A client certificate (extended key usage clientAuth) rather than a server one (serverAuth).
    hosts : tuple of str
        DNS names and IP addresses of the host, for the subject alternative names (each checked by
        :func:`check_host`: ValueError for ``'a b'``, ``''``, ``'*'``, ``'999.1.1.1'``, a newline).
    days : int
        Validity [days].

    Returns
    -------
    (Path, Path)
        The certificate (DER) and the private key (PEM).
    """
    from asyncua.crypto import cert_gen
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding
    from cryptography.x509.oid import ExtendedKeyUsageOID

    if isinstance(hosts, str) or not hosts:
        raise ValueError(f"hosts must be a non-empty tuple of host names, got {show(hosts)}")
    for h in hosts:
        check_host("host", h)
    san: list[x509.GeneralName] = [x509.UniformResourceIdentifier(application_uri)]
    for h in hosts:
        try:
            san.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            san.append(x509.DNSName(h))
    usage = ExtendedKeyUsageOID.CLIENT_AUTH if client else ExtendedKeyUsageOID.SERVER_AUTH
    key = cert_gen.generate_private_key()
    cert = cert_gen.generate_self_signed_app_certificate(key, name, {"organizationName": "pbrlab"}, san, [usage],
                                                         days=days)
    d = Path(directory)
    key_path = _atomic(d / f"{name}-key.pem", cert_gen.dump_private_key_as_pem(key), 0o600)
    cert_path = _atomic(d / f"{name}-cert.der", cert.public_bytes(Encoding.DER), 0o644)
    return cert_path, key_path


@dataclass(frozen=True)
class SecurityConfig:
    """Security of the virtual reactor.

    Parameters
    ----------
    cert, key : Path
        The server's certificate (DER or PEM) and private key (PEM).
    trusted : Path
        Directory of the trusted client certificates (``*.der``, ``*.pem``; certificates only, no keys).
    users : Path, optional
        Users file (:func:`write_users`); without it, only anonymous reading is possible.
    application_uri : str
        The server's application URI (must be in its certificate).
    """

    cert: Path
    key: Path
    trusted: Path
    users: Path | None = None
    application_uri: str = SERVER_URI

    def __post_init__(self) -> None:
        for name in ("cert", "key"):
            p = Path(getattr(self, name))
            if not p.is_file():
                raise ValueError(f"security: {name} file {str(p)!r} does not exist")
            object.__setattr__(self, name, p)
        t = Path(self.trusted)
        if not t.is_dir():
            raise ValueError(f"security: trusted certificates directory {str(t)!r} does not exist")
        object.__setattr__(self, "trusted", t)
        if self.users is not None:
            object.__setattr__(self, "users", Path(self.users))
            load_users(self.users)


class PasswordUsers:
    """asyncua user manager: a known user with the right password gets the User role, anonymous the Anonymous role.

    No login gets the Admin role; a refused login is logged with its user name, never its password.

    Parameters
    ----------
    users : mapping of str to str
        ``{user name: scrypt hash}``, as :func:`load_users` returns.
    """

    def __init__(self, users: Mapping[str, str]) -> None:
        self._users = dict(users)

    def get_user(self, iserver: Any, username: str | None = None, password: str | None = None,
                 certificate: Any = None) -> User | None:
        """The user of a session (asyncua calls it on ActivateSession).

        Parameters
        ----------
        iserver : asyncua.server.internal_server.InternalServer
            The server (not used).
        username : str, optional
            User name of the login; None: an anonymous session.
        password : str, optional
            Password of the login.
        certificate : object, optional
            The client's certificate (not used: the secure channel has checked it already).

        Returns
        -------
        asyncua.crypto.permission_rules.User or None
            A User-role user for a known name with the right password, an Anonymous-role one without a
            user name; None (login refused) otherwise.
        """
        if username is None:
            return User(role=UserRole.Anonymous)
        stored = self._users.get(username)
        if stored is None or password is None or not verify_password(password, stored):
            log.warning("login refused for user %r", username)
            return None
        return User(role=UserRole.User, name=username)


class ReadOnlyAnonymous(PermissionRuleset):
    """Users may use every service a client needs; anonymous ones all of them but Write."""

    def __init__(self) -> None:
        ids = set(map(ua.NodeId, USER_TYPES))
        self._allowed = {UserRole.User: ids,
                         UserRole.Anonymous: ids - {ua.NodeId(ua.ObjectIds.WriteRequest_Encoding_DefaultBinary)}}

    def check_validity(self, user: User, action_type_id: ua.NodeId, body: Any) -> bool:
        """Whether ``user`` may send a request of type ``action_type_id`` (asyncua calls it per request).

        Parameters
        ----------
        user : asyncua.crypto.permission_rules.User
            The session's user (from :meth:`PasswordUsers.get_user`).
        action_type_id : asyncua.ua.NodeId
            The binary encoding id of the request (e.g. WriteRequest_Encoding_DefaultBinary).
        body : object
            The request (not used).

        Returns
        -------
        bool
            True for a User-role user and a request a client needs, or an Anonymous one and any of them
            but Write; False otherwise (Admin included).
        """
        return action_type_id in self._allowed.get(user.role, set())


async def apply_server_security(server: Any, cfg: SecurityConfig | None) -> None:
    """Set up the security of an asyncua ``Server`` (after ``init()``, before ``start()``).

    Remote administrator rights are always off.

    Parameters
    ----------
    server : asyncua.Server
        The server to configure.
    cfg : SecurityConfig or None
        Basic256Sha256 SignAndEncrypt only, with the trusted client certificates, the users file
        (:class:`PasswordUsers`) and anonymous sessions read-only (:class:`ReadOnlyAnonymous`);
        None: the NoSecurity policy only.

    Raises
    ------
    ValueError
        The users file of ``cfg`` is missing or malformed.
    """
    server.iserver.allow_remote_admin = False
    if cfg is None:
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        return
    await server.set_application_uri(cfg.application_uri)
    await server.load_certificate(str(cfg.cert))
    await server.load_private_key(str(cfg.key))
    server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt],
                               permission_ruleset=ReadOnlyAnonymous())
    store = TrustStore([cfg.trusted], [])
    await store.load()
    server.set_certificate_validator(CertificateValidator(
        CertificateValidatorOptions.TRUSTED_VALIDATION | CertificateValidatorOptions.PEER_CLIENT, store))
    server.iserver.user_manager = PasswordUsers(load_users(cfg.users) if cfg.users is not None else {})
    server.set_identity_tokens([ua.AnonymousIdentityToken, ua.UserNameIdentityToken])


def is_anonymous(user: Any) -> bool:
    """Whether a session's user logged in anonymously.

    Parameters
    ----------
    user : object
        The session's user (asyncua's ``User``, or None for the server's own session).

    Returns
    -------
    bool
        True for the Anonymous role; False otherwise (None included).
    """
    return getattr(user, "role", None) == UserRole.Anonymous


@dataclass(frozen=True)
class ClientSecurity:
    """A client's credentials: its certificate and key, the server's certificate, a user name and password.

    Parameters
    ----------
    cert, key : Path
        The client's certificate (DER or PEM; its URI names the client) and private key (PEM).
    server_cert : Path, optional
        The server's certificate (else taken from the server's endpoint description).
    user : str, optional
        User name (else anonymous).
    password : str, optional
        Password (never shown in the repr nor logged).
    """

    cert: Path
    key: Path
    server_cert: Path | None = None
    user: str | None = None
    password: str | None = field(default=None, repr=False)


class _NoSessionActivation(logging.Filter):
    """Drops asyncua's DEBUG dump of ActivateSessionRequest, which holds the user's password."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "ActivateSession" not in str(record.msg) and not any("ActivateSession" in type(a).__name__
                                                                    for a in (record.args or ()))


_REDACT = _NoSessionActivation()


async def configure_client(client: Any, cfg: ClientSecurity) -> None:
    """Set an asyncua ``Client`` (before ``connect()``) to Basic256Sha256 SignAndEncrypt with ``cfg``'s credentials.

    Also keeps asyncua's client from logging the session activation (its DEBUG dump holds the password).

    Parameters
    ----------
    client : asyncua.Client
        The client to configure; its application URI is set to the first URI in the subject alternative
        names of ``cfg.cert``, if any.
    cfg : ClientSecurity
        The client's certificate and key, the server's certificate, and the login (None: anonymous).
    """
    from cryptography import x509

    for name in ("asyncua.client.ua_client.UASocketProtocol", "asyncua.client.ua_client.UaClient"):
        lg = logging.getLogger(name)
        if _REDACT not in lg.filters:
            lg.addFilter(_REDACT)

    cert = await uacrypto.load_certificate(str(cfg.cert))
    try:
        uris = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value.get_values_for_type(
            x509.UniformResourceIdentifier)
    except x509.ExtensionNotFound:
        uris = []
    if uris:
        client.application_uri = uris[0]
    await client.set_security(security_policies.SecurityPolicyBasic256Sha256, str(cfg.cert), str(cfg.key),
                              server_certificate=None if cfg.server_cert is None else str(cfg.server_cert),
                              mode=ua.MessageSecurityMode.SignAndEncrypt)
    if cfg.user is not None:
        client.set_user(cfg.user)
        client.set_password(cfg.password or "")


LAB_FILES = {"server_cert": "server-cert.der", "server_key": "server/server-key.pem", "client_cert": "client-cert.der",
             "client_key": "client/client-key.pem", "trusted": "trusted", "users": "users.toml"}
"""Layout of a lab security folder made by :func:`make_lab` (``pbrlab live certs``), relative to it."""


def make_lab(directory: str | Path, *, users: Mapping[str, str] | None = None, hosts: tuple[str, ...] = (
        "localhost", "127.0.0.1"), days: int = 3650) -> Path:
    """Make a lab's security folder: a server pair, a client pair, the trusted directory and a users file.

    The keys sit in their own subfolders (``server/``, ``client/``, mode 0600) and the client's certificate
    is copied into ``trusted/``, which holds certificates only (asyncua's trust store reads every file there).
    Give the server the whole folder (``serve-plant --security DIR``) and a client ``client-cert.der``,
    ``client/client-key.pem`` and ``server-cert.der`` (``control --security DIR``).

    Parameters
    ----------
    directory : path
        The folder to fill (created).
    users : mapping of str to str, optional
        ``{user name: password}`` for the users file (only salted hashes are written).
    hosts : tuple of str
        DNS names and IP addresses of the server host, for its certificate (each checked by :func:`check_host`,
        before anything is written).
    days : int
        Validity of both certificates [days].

    Returns
    -------
    Path
        The folder.
    """
    for h in hosts if isinstance(hosts, tuple | list) else (hosts,):
        check_host("host", h)
    d = Path(directory)
    cert, _ = make_certificate(d / "server", "server", application_uri=SERVER_URI, hosts=hosts, days=days)
    os.replace(cert, d / LAB_FILES["server_cert"])
    cert, _ = make_certificate(d / "client", "client", application_uri=CLIENT_URI, client=True, days=days)
    os.replace(cert, d / LAB_FILES["client_cert"])
    (d / "trusted").mkdir(exist_ok=True)
    _atomic(d / "trusted" / "client-cert.der", (d / LAB_FILES["client_cert"]).read_bytes(), 0o644)
    if users:
        write_users(d / LAB_FILES["users"], users)
    return d


def lab_server_security(directory: str | Path) -> SecurityConfig:
    """The server's :class:`SecurityConfig` from a folder made by :func:`make_lab` (ValueError if incomplete).

    Parameters
    ----------
    directory : path
        The lab folder (``pbrlab live certs --out DIR``).

    Returns
    -------
    SecurityConfig
    """
    d = Path(directory)
    users = d / LAB_FILES["users"]
    return SecurityConfig(cert=d / LAB_FILES["server_cert"], key=d / LAB_FILES["server_key"],
                          trusted=d / LAB_FILES["trusted"], users=users if users.exists() else None)


def lab_client_security(directory: str | Path, *, user: str | None = None,
                        password: str | None = None) -> ClientSecurity:
    """A client's :class:`ClientSecurity` from a folder made by :func:`make_lab` (ValueError if incomplete).

    Parameters
    ----------
    directory : path
        The lab folder (``pbrlab live certs --out DIR``).
    user, password : str, optional
        Credentials of a user of the server's users file (both or neither; else anonymous, read-only).

    Returns
    -------
    ClientSecurity
    """
    d = Path(directory)
    paths = {k: d / LAB_FILES[k] for k in ("client_cert", "client_key", "server_cert")}
    for name, p in paths.items():
        if not p.is_file():
            raise ValueError(f"security: {name.replace('_', ' ')} file {str(p)!r} does not exist "
                             "(make the folder with `pbrlab live certs`)")
    if (user is None) != (password is None):
        raise ValueError("security: give both a user name and a password, or neither")
    return ClientSecurity(cert=paths["client_cert"], key=paths["client_key"], server_cert=paths["server_cert"],
                          user=user, password=password)


__all__ = ["LAB_FILES", "lab_client_security", "lab_server_security", "make_lab",
           "CLIENT_URI", "SERVER_URI", "ClientSecurity", "PasswordUsers", "ReadOnlyAnonymous", "SecurityConfig",
           "apply_server_security", "check_host", "configure_client", "hash_password", "is_anonymous", "load_users",
           "make_certificate", "verify_password", "write_users"]
