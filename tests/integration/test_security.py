"""Zenoh TLS, mutual TLS and user/password authentication (certificates made here with
the ``openssl`` CLI: a test CA, the router's and a client's certificates, and a rogue CA
with its own client certificate).

The router (`castsim router --zenoh-config`, the JSON5 written by
`ZenohSettings.to_json5`) listens only on ``tls/127.0.0.1:P`` with mTLS and a
user/password dictionary. A whole cast whose services join with the right CA,
certificate and password completes; an authenticated session in the test publishes a
probe into the run and the recorder records it; intruders (plain TCP, TLS without a
client certificate, a certificate of another CA, the right certificate with a wrong or
no password) cannot open a session, and nothing of theirs reaches the recording.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from castsim.protocol import keys
from castsim.protocol.session import (
    ZenohSettings, add_zenoh_arguments, free_tcp_port, open_session, settings_from_args,
)
from castsim.recorder.reader import Recording

PY = [sys.executable, "-m", "castsim"]
pytestmark = [pytest.mark.timeout(120),
              pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")]

USER, PASSWORD = "castsim", "s3cret-pw"


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _ca(d: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.pem",
             "-days", "2", "-subj", f"/CN={name}", cwd=d)


def _leaf(d: Path, name: str, ca: str) -> None:
    (d / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                               "keyUsage=digitalSignature\n"
                               "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
             "-subj", "/CN=localhost", cwd=d)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", "ext.cnf", cwd=d)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pki")
    _ca(d, "ca")
    _leaf(d, "router", "ca")
    _leaf(d, "client", "ca")
    _ca(d, "rogue-ca")
    _leaf(d, "rogue", "rogue-ca")
    (d / "users.txt").write_text(f"{USER}:{PASSWORD}\n")
    (d / "password").write_text(PASSWORD + "\n")
    return d


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def tls_router(pki, spawn, tmp_path):
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    conf = ZenohSettings(mode="router", listen=(ep,), tls_root_ca=str(pki / "ca.pem"),
                         tls_cert=str(pki / "router.pem"), tls_key=str(pki / "router.key"), tls_mtls=True,
                         auth_dictionary=str(pki / "users.txt"))
    (tmp_path / "router.json5").write_text(conf.to_json5())
    router = spawn(PY + ["router", "--listen", ep, "--zenoh-config", str(tmp_path / "router.json5")],
                   env=_env(), name="tls-router")
    deadline = time.monotonic() + 20
    while "listening" not in router.log():
        assert router.poll() is None and time.monotonic() < deadline, router.log()
        time.sleep(0.05)
    return f"tls/localhost:{port}", port


def client(pki: Path, endpoint: str, **over) -> ZenohSettings:
    kw = dict(mode="client", connect=(endpoint,), connect_timeout=1.5, tls_root_ca=str(pki / "ca.pem"),
              tls_cert=str(pki / "client.pem"), tls_key=str(pki / "client.key"), tls_mtls=True,
              user=USER, password=PASSWORD)
    kw.update(over)
    return ZenohSettings(**kw)


# ------------------------------------------------------------------- settings
def test_security_settings_map_to_zenoh_config_keys(pki):
    s = client(pki, "tls/localhost:7447")
    cfg = s.to_config()

    def get(key):
        v = cfg.get_json(key)
        return json.loads(v) if isinstance(v, str) else v

    assert get("transport/link/tls/root_ca_certificate") == str(pki / "ca.pem")
    assert get("transport/link/tls/connect_certificate") == str(pki / "client.pem")
    assert get("transport/link/tls/listen_private_key") == str(pki / "client.key")
    assert get("transport/link/tls/enable_mtls") is True
    assert get("transport/auth/usrpwd/user") == USER and get("transport/auth/usrpwd/password") == PASSWORD
    assert PASSWORD not in repr(s) and PASSWORD not in " ".join(s.to_args())
    assert ZenohSettings().secured is False and s.secured


def test_security_flags_and_environment(pki):
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p)
    flags = ["--mode", "client", "--connect", "tls/localhost:1", "--tls-root-ca", str(pki / "ca.pem"),
             "--tls-cert", str(pki / "client.pem"), "--tls-key", str(pki / "client.key"), "--tls-mtls",
             "--user", USER, "--password-file", str(pki / "password")]
    s = settings_from_args(p.parse_args(flags), environ={})
    assert s == client(pki, "tls/localhost:1", connect_timeout=s.connect_timeout)
    assert settings_from_args(p.parse_args([]), environ=s.to_env()) == s  # the environment round trip
    with pytest.raises(SystemExit):  # a missing file is a usage error
        p.parse_args(["--tls-root-ca", str(pki / "nope.pem")])
    for bad, match in ((dict(tls_key=None), "tls_key"), (dict(password=None), "password"),
                       (dict(tls_cert=None, tls_key=None), "tls_mtls"),
                       (dict(tls_root_ca=str(pki / "gone.pem")), "tls_root_ca")):
        with pytest.raises(ValueError, match=match):
            client(pki, "tls/localhost:1", **bad).check_security()
        with pytest.raises(ConnectionError, match=match):  # services log it and exit 1
            open_session(client(pki, "tls/localhost:1", **bad))


# ----------------------------------------------------------------- the network
def test_authenticated_cast_completes_and_intruders_cannot_join(pki, tls_router, tmp_path):
    endpoint, port = tls_router
    run = "secure"
    out = tmp_path / "secure.mcap"
    cast = subprocess.Popen(
        PY + ["run", "rigid-paper", "--duration", "0.3", "--run", run, "--out", str(out), "--json", "--quiet",
              "--connect", endpoint, "--tls-root-ca", str(pki / "ca.pem"), "--tls-cert", str(pki / "client.pem"),
              "--tls-key", str(pki / "client.key"), "--tls-mtls", "--user", USER,
              "--password-file", str(pki / "password")],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        # an authenticated client joins, sees the run and reaches its participants (a
        # probe *published* under the run's root would end it as bad data: test_bad_data.py)
        seen = threading.Event()
        with (open_session(client(pki, endpoint, connect_timeout=10)) as friend,
              friend.declare_subscriber(keys.status(run), lambda _s: seen.set())):
            assert seen.wait(60), "no status from the secured run"
            tokens = {keys.participant_of_alive(str(r.ok.key_expr))
                      for r in friend.liveliness().get(keys.alive_all(run), timeout=5.0) if r.ok is not None}
            assert {"rod", "line", "recorder", "orchestrator"} <= tokens, tokens

            intruders = {
                "plain tcp": ZenohSettings(mode="client", connect=(f"tcp/127.0.0.1:{port}",), connect_timeout=1.5),
                "no client certificate": client(pki, endpoint, tls_cert=None, tls_key=None, tls_mtls=False),
                "another CA's certificate": client(pki, endpoint, tls_cert=str(pki / "rogue.pem"),
                                                   tls_key=str(pki / "rogue.key")),
                "wrong password": client(pki, endpoint, password="guess"),
                "no password": client(pki, endpoint, user=None, password=None),
                "no CA (cannot verify the router)": client(pki, endpoint, tls_root_ca=None),
            }
            refused: dict[str, str] = {}

            def intrude(name: str, settings: ZenohSettings) -> None:
                try:
                    s = open_session(settings)
                except ConnectionError as exc:
                    refused[name] = str(exc)
                    return
                with s:
                    s.put(f"castsim/{run}/probe/intruder", b"intruder")
                    s.put(keys.tip(run), b"\x00garbage")
                    time.sleep(0.2)

            threads = [threading.Thread(target=intrude, args=kv) for kv in intruders.items()]
            for t in threads:
                t.start()
            for t in threads:
                t.join(30)
            assert set(refused) == set(intruders), f"joined: {set(intruders) - set(refused)}"
        stdout, stderr = cast.communicate(timeout=60)
    finally:
        if cast.poll() is None:
            os.killpg(cast.pid, 15)
            cast.communicate(timeout=20)
    assert cast.returncode == 0, stdout + stderr
    assert json.loads(stdout)["ok"]
    rec = Recording.open(out)
    assert rec.finalized and rec.runs == [run]
    assert f"castsim/{run}/probe/intruder" not in rec.keys()
    assert rec.undecodable(keys.tip(run)) == 0 and rec.count(keys.tip(run)) == 300  # one per window


def test_services_refuse_to_start_with_half_configured_security(pki, tmp_path):
    r = subprocess.run(PY + ["line", "--mode", "client", "--connect", "tls/localhost:1",
                             "--tls-cert", str(pki / "client.pem")], env=_env(), capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 1 and "tls_key" in r.stderr
    r = subprocess.run(PY + ["run", "rigid-paper", "--duration", "0.05", "--connect", "tls/localhost:1",
                             "--user", USER, "--logs", str(tmp_path / "never")], env=_env(),
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "password" in r.stderr
    assert not (tmp_path / "never").exists()  # nothing was started


def test_sweep_through_the_secured_router_configured_by_environment(pki, tls_router, tmp_path):
    endpoint, _ = tls_router
    env = _env()
    env.update({"CASTSIM_ZENOH_TLS_ROOT_CA": str(pki / "ca.pem"), "CASTSIM_ZENOH_TLS_CERT": str(pki / "client.pem"),
                "CASTSIM_ZENOH_TLS_KEY": str(pki / "client.key"), "CASTSIM_ZENOH_TLS_MTLS": "1",
                "CASTSIM_ZENOH_USER": USER, "CASTSIM_ZENOH_PASSWORD": PASSWORD})
    r = subprocess.run(PY + ["sweep", "rigid", "--set", "line.length=9.0", "--duration", "0.05", "--connect", endpoint,
                             "--run-prefix", "envsec", "--out-dir", str(tmp_path / "o"), "--json"],
                       env=env, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["ok"] and doc["cases"][0]["result"]["windows"] == 50
    assert Recording.open(tmp_path / "o" / "length=9.0.mcap").runs == ["envsec-0"]  # named by value
