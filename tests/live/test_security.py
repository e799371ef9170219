"""Security of the virtual reactor (pbrlab.live.security): Basic256Sha256 SignAndEncrypt, certificates, users.

Raw asyncua clients over loopback, port 0; every wait bounded (``run``'s limit, client timeouts).
"""

from __future__ import annotations

import logging
import shutil

import pytest
from asyncua import Client, ua
from cryptography import x509

from pbrlab.live.security import (
    CLIENT_URI,
    SERVER_URI,
    ClientSecurity,
    SecurityConfig,
    configure_client,
    hash_password,
    load_users,
    make_certificate,
    verify_password,
    write_users,
)
from pbrlab.live.server import ServerConfig, VirtualReactor
from tests.live.test_server import LOCAL, Probe, run

PASSWORD = "s3cret-Tomato-42"
REFUSED = (ua.UaError, OSError, TimeoutError)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    srv = make_certificate(d / "server", "reactor", application_uri=SERVER_URI)
    good = make_certificate(d / "client", "runtime", application_uri=CLIENT_URI, client=True)
    (d / "trusted").mkdir()
    shutil.copy(good[0], d / "trusted")                       # the server trusts the runtime's certificate only
    bad = make_certificate(d / "other", "intruder", application_uri="urn:intruder", client=True)
    users = write_users(d / "users.toml", {"operator": PASSWORD, "admin": "admin-" + PASSWORD})
    return {"dir": d, "server": srv, "good": good, "bad": bad, "users": users}


def test_passwords_are_salted_hashes(lab):
    h1, h2 = hash_password(PASSWORD), hash_password(PASSWORD)
    assert h1 != h2 and h1.startswith("scrypt$")
    assert verify_password(PASSWORD, h1) and not verify_password(PASSWORD + "x", h1)
    assert not verify_password(PASSWORD, "md5$whatever")
    text = lab["users"].read_text()
    assert PASSWORD not in text and set(load_users(lab["users"])) == {"operator", "admin"}
    assert lab["users"].stat().st_mode & 0o077 == 0
    assert PASSWORD not in repr(ClientSecurity(lab["good"][0], lab["good"][1], user="operator", password=PASSWORD))


def test_certificate_carries_the_application_uri(lab):
    cert_path, key_path = lab["server"]
    cert = x509.load_der_x509_certificate(cert_path.read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.UniformResourceIdentifier) == [SERVER_URI]
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    assert key_path.stat().st_mode & 0o077 == 0


def test_security_config_is_checked(lab, tmp_path):
    with pytest.raises(ValueError, match="cert file"):
        SecurityConfig(tmp_path / "none.der", lab["server"][1], lab["dir"] / "trusted")
    with pytest.raises(ValueError, match="trusted certificates directory"):
        SecurityConfig(*lab["server"], tmp_path / "nodir")


def test_refusals_and_acceptance(lab, caplog):
    """Anonymous: read yes, write no; wrong password and untrusted certificate refused; the right ones accepted."""
    sec = SecurityConfig(*lab["server"], trusted=lab["dir"] / "trusted", users=lab["users"])
    cert, key = lab["good"]

    async def client(cs: ClientSecurity) -> Client:
        c = Client(r.endpoint, timeout=3)
        await configure_client(c, cs)
        return c

    async def body():
        nonlocal r
        async with VirtualReactor(ServerConfig(endpoint=LOCAL, lockstep=True, security=sec)) as r:
            with pytest.raises(REFUSED):                      # no security: no endpoint for it
                async with Client(r.endpoint, timeout=3) as c:
                    await c.nodes.objects.read_browse_name()
            async with await client(ClientSecurity(cert, key, lab["server"][0])) as c:    # anonymous
                p = await Probe(c).resolve()
                assert (await p.read("tick"))["tick"].Value.Value == 0
                with pytest.raises(ua.UaStatusCodeError) as e:
                    await p.write("d_target", 0.2)
                assert e.value.code == ua.StatusCodes.BadUserAccessDenied
            with pytest.raises(ua.UaStatusCodeError) as e:         # wrong password
                async with await client(ClientSecurity(cert, key, lab["server"][0], "operator", "wrong")):
                    pass
            assert e.value.code == ua.StatusCodes.BadUserAccessDenied
            with pytest.raises(REFUSED):                          # untrusted certificate
                async with await client(ClientSecurity(*lab["bad"], lab["server"][0], "operator", PASSWORD)) as c:
                    await c.nodes.objects.read_browse_name()
            async with await client(ClientSecurity(cert, key, lab["server"][0], "operator", PASSWORD)) as c:
                p = await Probe(c).resolve()
                assert await p.write("d_target", 0.2) == 0
                assert await p.write("clock", 1.0) == ua.StatusCodes.BadUserAccessDenied
            async with await client(ClientSecurity(cert, key, lab["server"][0], "admin", "admin-" + PASSWORD)) as c:
                p = await Probe(c).resolve()                     # "admin" is no administrator here
                assert await p.write("clock", 1.0) == ua.StatusCodes.BadUserAccessDenied
            assert r.D == 0.2 or r.k >= 1

    r = None
    with caplog.at_level(logging.DEBUG):
        run(body(), 60)
    assert not _debug_where(caplog), _debug_where(caplog)


def _debug_where(caplog):
    return [(r.name, r.getMessage()[:300]) for r in caplog.records if PASSWORD in r.getMessage()]


@pytest.mark.parametrize("host", ["a b", "", "*", "999.1.1.1", "plc\nlab", "a" * 64 + ".example", "-plc.lab",
                                  "plc_1.lab", "1.2.3"])
def test_live_certs_refuses_a_host_that_is_no_name_nor_address(tmp_path, capsys, host):
    """Issue 16, item 15: these were written into the server certificate; now one line, exit 2, nothing made."""
    from pbrlab.cli import main
    from pbrlab.live.security import check_host

    with pytest.raises(ValueError, match="must be a DNS name"):
        check_host("host", host)
    out = tmp_path / "lab"
    assert main(["live", "certs", "--out", str(out), f"--host={host}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error: --host must be a DNS name") and err.count("\n") == 1, err
    assert not out.exists()
    with pytest.raises(ValueError, match="host must be"):
        make_certificate(tmp_path / "c", "x", application_uri=SERVER_URI, hosts=("localhost", host))
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("host", ["localhost", "127.0.0.1", "::1", "plc-1.lab.example", "xn--bcher-kva.example",
                                  "reactor."])
def test_host_names_and_addresses_pass(host):
    from pbrlab.live.security import check_host

    assert check_host("host", host) == host
