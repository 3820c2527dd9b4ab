"""Certificates for a mutual-TLS Zenoh deployment: a local certificate authority and one certificate per
identity.

In the deployment of `configs/zenoh/`, every session reaches the others only through one router, over
Zenoh's TLS link with `enable_mtls`: both ends of each link show a certificate signed by the deployment's
CA, or the link is refused. The router's access control then takes each client's certificate common name
(CN) as its subject: only CN `planner` may put on `<prefix>/arm/command`, only CN `operator` on
`<prefix>/arm/control`. The certificates are therefore the identities, and this module makes them with
the `openssl` command line (no Python dependency): P-256 keys, the CA's key kept to sign more.

Files in the output folder: `ca.pem` (every session trusts it), `ca.key` (signs; keep it off the
robot), and `<identity>.pem`, `<identity>.key` for each identity. Private keys are written mode 0600;
they never belong in git (`configs/zenoh/.gitignore` keeps the default folder out).
"""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
import shutil
import subprocess
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ttbot.errors import ConfigError, TTBotError

IDENTITIES = ("router", "bridge", "cameras", "perception", "predictor", "planner", "operator")
ROUTER = "router"
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


class CredentialsError(TTBotError):
    """The certificates could not be made (no `openssl`, or it failed); the message says why."""


def _openssl(*args: str) -> None:
    """Run `openssl` with `args`; `CredentialsError` with its own message if it fails."""
    exe = shutil.which("openssl")
    if exe is None:
        raise CredentialsError("making certificates needs the openssl command (e.g. apt install openssl)")
    done = subprocess.run([exe, *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise CredentialsError(f"openssl {args[0]} failed: {done.stderr.strip()}")


def _private_file(path: Path) -> None:
    """Create `path` empty, mode 0600: the key openssl then writes into it is never readable by others."""
    path.unlink(missing_ok=True)
    os.close(os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600))


def _san(host: str) -> str:
    """A subjectAltName entry: `IP:` for an address, `DNS:` for a host name; `ConfigError` otherwise."""
    try:
        return f"IP:{ipaddress.ip_address(host)}"
    except ValueError:
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]{0,252})", host):
            raise ConfigError(f"router host {host!r}: give an IP address or a DNS name") from None
        return f"DNS:{host}"


def make_ca(out_dir: Path, days: int) -> None:
    """A self-signed CA (`ca.pem`, `ca.key`) in `out_dir`, valid for `days` [days]."""
    _private_file(out_dir / "ca.key")
    _openssl(
        "req", "-x509", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
        "-keyout", str(out_dir / "ca.key"), "-out", str(out_dir / "ca.pem"), "-days", str(days),
        "-subj", "/CN=ttbot deployment CA",
        "-addext", "basicConstraints=critical,CA:TRUE",
        "-addext", "keyUsage=critical,keyCertSign,cRLSign",
    )  # fmt: skip


def make_identity(out_dir: Path, name: str, days: int, hosts: Iterable[str] = DEFAULT_HOSTS) -> None:
    """`<name>.pem` (CN = `name`, signed by the CA in `out_dir`) and its key `<name>.key`.

    The router's certificate is a TLS server's: it names `hosts` (what the clients connect to, checked by
    them). The others are client certificates: the router checks only that the CA signed them.
    """
    if not _NAME.fullmatch(name):
        raise ConfigError(f"identity {name!r}: use letters, digits, '.', '_' or '-' (at most 64)")
    if name == ROUTER:
        usage = "serverAuth,clientAuth"
        extra = f"subjectAltName={','.join(_san(h) for h in hosts)}\n"
    else:
        usage, extra = "clientAuth", ""
    key, cert = out_dir / f"{name}.key", out_dir / f"{name}.pem"
    _private_file(key)
    with tempfile.TemporaryDirectory() as tmp:
        csr, ext = Path(tmp) / "req.csr", Path(tmp) / "ext.cnf"
        ext.write_text(
            "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
            f"extendedKeyUsage={usage}\n{extra}"
        )
        _openssl(
            "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
            "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}",
        )  # fmt: skip
        _openssl(
            "x509", "-req", "-in", str(csr), "-CA", str(out_dir / "ca.pem"),
            "-CAkey", str(out_dir / "ca.key"), "-set_serial", str(secrets.randbits(127)),
            "-days", str(days), "-extfile", str(ext), "-out", str(cert),
        )  # fmt: skip


def make_certificates(
    out_dir: str | Path,
    identities: Iterable[str] = IDENTITIES,
    *,
    hosts: Iterable[str] = DEFAULT_HOSTS,
    days: int = 365,
) -> list[Path]:
    """Certificates for `identities` in `out_dir`, signed by the CA there (made first if it is missing,
    kept if present, so that adding an identity later keeps the others valid); the files written.

    Args:
        out_dir: the folder (created if needed).
        identities: the certificates' common names, the subjects of the router's access control.
        hosts: the names and addresses the router is reached at (its certificate's subjectAltName).
        days: validity of the new certificates [days].
    """
    if days < 1:
        raise ConfigError(f"certificate validity must be at least 1 day, got {days}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if not ((out / "ca.pem").is_file() and (out / "ca.key").is_file()):
        make_ca(out, days)
        written += [out / "ca.pem", out / "ca.key"]
    hosts = list(hosts)
    for name in identities:
        make_identity(out, name, days, hosts)
        written += [out / f"{name}.pem", out / f"{name}.key"]
    return written
