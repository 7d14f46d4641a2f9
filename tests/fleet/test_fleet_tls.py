"""The fleet over mutual TLS, set up as docs/fleet.md tells a deployment to: the agent
and a console each given a Zenoh configuration file (--zenoh-config) with its
certificate, its key and the fleet's CA, and the agent's access control; a peer
without a certificate of the CA's cannot connect, and one the CA signed that is no
console's can neither stop the vehicle nor learn what it is."""

import json
import subprocess
import time

import pytest
import zenoh

from app.fleet import keys
from app.fleet.zconfig import fleet_config
from app.session.intents import EStop
from tests.drivers.helpers import wait_for
from tests.fleet.helpers import AgentProcess, console_link

pytestmark = pytest.mark.fleet


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def _certificates(d) -> dict:
    """A CA, and certificates it signed for the agent and a console (127.0.0.1)."""
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
             "/CN=fleet-ca", "-keyout", str(d / "ca.key"), "-out", str(d / "ca.pem"))  # fmt: skip
    ext = d / "leaf.ext"
    ext.write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    for name in ("agent", "console", "intruder", "stranger-ca"):
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}",
                 "-keyout", str(d / f"{name}.key"), "-out", str(d / f"{name}.csr"))  # fmt: skip
    for name in ("agent", "console", "intruder"):
        _openssl("x509", "-req", "-in", str(d / f"{name}.csr"), "-CA", str(d / "ca.pem"),
                 "-CAkey", str(d / "ca.key"), "-CAcreateserial", "-days", "1",
                 "-extfile", str(ext), "-out", str(d / f"{name}.pem"))  # fmt: skip
    # a certificate of another CA (its own): what a stranger could make
    _openssl("x509", "-req", "-in", str(d / "stranger-ca.csr"), "-signkey",
             str(d / "stranger-ca.key"), "-days", "1", "-extfile", str(ext),
             "-out", str(d / "stranger-ca.pem"))  # fmt: skip
    return {n: str(d / n) for n in ("ca.pem", "agent", "console", "intruder", "stranger-ca")}


def _config(path, tls: dict, access_control: dict | None = None) -> str:
    conf = {"transport": {"link": {"tls": tls}}}
    if access_control is not None:
        conf["access_control"] = access_control
    path.write_text(json.dumps(conf))
    return str(path)


def _client(tmp_path, c: dict, name: str) -> str:
    """A client's configuration: the fleet's CA, and `name`'s certificate and key."""
    tls = {
        "root_ca_certificate": c["ca.pem"],
        "connect_certificate": c[name] + ".pem",
        "connect_private_key": c[name] + ".key",
        "enable_mtls": True,
    }
    return _config(tmp_path / f"{name}.json5", tls)


def _keys(*names: str) -> list[str]:
    return [f"{keys.PREFIX}/*/{n}" for n in names]


# docs/fleet.md's access control on the agent: consoles (by their certificate's common
# name) may post and watch; anyone else the CA signed may do nothing
ACCESS_CONTROL = {
    "enabled": True,
    "default_permission": "deny",
    "rules": [
        {"id": "post", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
         "key_exprs": _keys("intents", "estop", "heartbeat")},
        {"id": "watch", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber",
                      "liveliness_query"],
         "key_exprs": _keys("telemetry", "panorama", "view", "map", "info", "alive")},
        {"id": "served", "permission": "allow", "flows": ["egress"], "messages": ["put"],
         "key_exprs": _keys("telemetry", "panorama", "view", "map")},
        {"id": "answered", "permission": "allow", "flows": ["egress"],
         "messages": ["reply", "declare_queryable", "liveliness_token"],
         "key_exprs": _keys("info", "alive")},
        {"id": "heard", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber"], "key_exprs": _keys("intents", "estop", "heartbeat")},
    ],
    "subjects": [{"id": "consoles", "cert_common_names": ["console"]}],
    "policies": [
        {"rules": ["post", "watch", "served", "answered", "heard"], "subjects": ["consoles"]}
    ],
}  # fmt: skip


def test_mutual_tls_through_config_files(tmp_path):
    c = _certificates(tmp_path)
    agent_conf = _config(
        tmp_path / "agent.json5",
        {
            "root_ca_certificate": c["ca.pem"],
            "listen_certificate": c["agent"] + ".pem",
            "listen_private_key": c["agent"] + ".key",
            "enable_mtls": True,
        },
        ACCESS_CONTROL,
    )
    console_conf = _client(tmp_path, c, "console")
    agent = AgentProcess("rover-t", "--zenoh-config", agent_conf, scheme="tls")
    try:
        with console_link(agent.endpoint, "rover-t", "alpha", config_file=console_conf) as a:
            assert a.message()["vehicle_id"] == "rover-t"
            # a peer with a certificate of its own CA: the handshake fails, nothing heard
            stranger = fleet_config(
                connect=[agent.endpoint], config_file=_client(tmp_path, c, "stranger-ca")
            )
            stranger.insert_json5("connect/timeout_ms", "3000")
            with pytest.raises(zenoh.ZError):
                zenoh.open(stranger).close()
            # nor a plain TCP client on the TLS port
            plain = fleet_config(connect=[agent.endpoint.replace("tls/", "tcp/")])
            plain.insert_json5("connect/timeout_ms", "2000")
            with pytest.raises(zenoh.ZError):
                zenoh.open(plain).close()
            # a certificate of the fleet's CA, but no console's: it may not stop the
            # vehicle, nor ask what it is
            intruder = fleet_config(
                connect=[agent.endpoint], config_file=_client(tmp_path, c, "intruder")
            )
            z = zenoh.open(intruder)
            try:
                z.put(keys.key("rover-t", "estop"), b"{}")
                replies = list(z.get(keys.key("rover-t", "info"), timeout=2.0))
                assert not [r for r in replies if r.ok is not None]
                time.sleep(1.0)
                assert not a.snapshot().estopped
            finally:
                z.close()
            a.post(EStop("tls test", "alpha/page-1"))  # the console's own still works
            assert wait_for(lambda: a.snapshot().estopped, 3)
            assert keys.key("rover-t", "telemetry").startswith(keys.PREFIX)
    finally:
        assert agent.stop() == 0, agent.output()
    assert ".key" not in agent.output()  # the agent prints no key's path
