"""The dashboard's write password: read from the environment or a file, kept only as a salted scrypt hash.

The password is never taken from the command line (it would show in ``ps`` and the shell's
history), never stored in the historian, and compared in constant time
(:func:`hmac.compare_digest` of two scrypt digests).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path

PASSWORD_ENV = "PBRLAB_DASHBOARD_PASSWORD"
"""Environment variable holding the write password."""
MIN_LENGTH = 8
"""Shortest password accepted [characters]."""
_N, _R, _P = 2**14, 8, 1  # scrypt cost: about 20-50 ms a check
MAX_FILE_BYTES = 4096
"""Most bytes read from a password file (its first line is the password; :func:`verify_password` takes at most
1024 characters)."""


def _read_first_line(path: str | Path) -> str:
    """The first line of the regular file ``path``, read without blocking and bounded (ValueError otherwise).

    Opened with O_NONBLOCK, so that a FIFO never blocks the open; its kind is then checked on the descriptor
    (no race with a rename), and at most :data:`MAX_FILE_BYTES` are read: ``/dev/zero`` or a FIFO no longer hang.
    """
    where = f"the password file {str(path)!r}"
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise ValueError(f"cannot read {where}: {exc.strerror}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ValueError(f"{where} is not a regular file (a device, a FIFO or a folder); allowed: a file whose "
                             "first line is the password")
        data = os.read(fd, MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"cannot read {where}: {exc.strerror}") from None
    finally:
        os.close(fd)
    first = data.split(b"\n", 1)[0].rstrip(b"\r")
    if len(first) > MAX_FILE_BYTES - 1 or (len(data) > MAX_FILE_BYTES and b"\n" not in data):
        raise ValueError(f"{where}: its first line is longer than {MAX_FILE_BYTES - 1} bytes; allowed: a file "
                         "whose first line is the password")
    try:
        return first.decode()
    except UnicodeDecodeError:
        raise ValueError(f"{where}: its first line is not UTF-8 text") from None


def hash_password(password: str) -> str:
    """A salted scrypt hash of ``password``: ``"scrypt:N:r:p:SALT:DIGEST"`` (hex).

    Parameters
    ----------
    password : str
        At least :data:`MIN_LENGTH` characters.

    Returns
    -------
    str
        The hash, to give :func:`pbrlab.dashboard.serve_dashboard` as ``password_hash``.
    """
    if not isinstance(password, str) or len(password) < MIN_LENGTH:
        raise ValueError(f"the dashboard password must have at least {MIN_LENGTH} characters")
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(password.encode(), salt=salt, n=_N, r=_R, p=_P)
    return f"scrypt:{_N}:{_R}:{_P}:{salt.hex()}:{digest.hex()}"


def check_hash(password_hash: str) -> str:
    """``password_hash`` if it is one :func:`hash_password` writes; ValueError with one line otherwise."""
    parts = password_hash.split(":") if isinstance(password_hash, str) else []
    try:
        ok = (len(parts) == 6 and parts[0] == "scrypt" and all(int(x) > 0 for x in parts[1:4])
              and len(bytes.fromhex(parts[4])) >= 8 and len(bytes.fromhex(parts[5])) >= 16)
    except ValueError:
        ok = False
    if not ok:
        raise ValueError("password_hash is not a hash written by pbrlab.dashboard.hash_password "
                         "(allowed: 'scrypt:N:r:p:SALT:DIGEST')")
    return password_hash


def verify_password(password: object, password_hash: str) -> bool:
    """Whether ``password`` matches ``password_hash`` (digests compared in constant time).

    Parameters
    ----------
    password : str
        What the operator typed (anything else is a mismatch).
    password_hash : str
        A hash of :func:`hash_password`.

    Returns
    -------
    bool
        True on a match.
    """
    _, n, r, p, salt, digest = check_hash(password_hash).split(":")
    if not isinstance(password, str) or len(password) > 1024:
        password, expected = "", b"\x00"  # still spend the same work; never matches
    else:
        expected = bytes.fromhex(digest)
    got = hashlib.scrypt(password.encode(), salt=bytes.fromhex(salt), n=int(n), r=int(r), p=int(p),
                         dklen=len(bytes.fromhex(digest)))
    return hmac.compare_digest(got, expected)


def read_password(password_file: str | Path | None = None, environ: Mapping[str, str] | None = None) -> str:
    """The write password: the first line of ``password_file`` if given, else ``$PBRLAB_DASHBOARD_PASSWORD``.

    Parameters
    ----------
    password_file : str or Path, optional
        A regular file whose first line is the password (readable only by its owner, preferably); a device or a
        FIFO is refused, and at most :data:`MAX_FILE_BYTES` are read.
    environ : mapping, optional
        The environment (default ``os.environ``).

    Returns
    -------
    str
        The password.

    Raises
    ------
    ValueError
        No password given, an unreadable file, or one shorter than :data:`MIN_LENGTH`.
    """
    env = os.environ if environ is None else environ
    if password_file is not None:
        password = _read_first_line(password_file)
        where = f"the password file {str(password_file)!r}"
    else:
        password = env.get(PASSWORD_ENV, "")
        where = f"${PASSWORD_ENV}"
    if not password:
        raise ValueError(f"writes need a password: set ${PASSWORD_ENV} or give --password-file "
                         f"({where} is empty or not set)")
    if len(password) < MIN_LENGTH:
        raise ValueError(f"the password in {where} has {len(password)} characters; at least {MIN_LENGTH} are needed")
    return password
