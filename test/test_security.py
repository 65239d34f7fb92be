"""ROS 2 security (SROS2) with the PyPI wheels: what happens, checked, so the README stays true.

The keystore is built with openssl in the SROS2 layout (``public/``, ``private/``,
``enclaves/<name>/`` with identity and permissions CA certificates, the enclave's
certificate and key, and governance and permissions signed as S/MIME). The finding, on
ros-kilted-rclpy 9.1.2 with its Fast DDS 3.2.2 wheel: Fast DDS was built without
``-DSECURITY=ON``, so a node whose enclave is found cannot be created at all, in Enforce
and in Permissive mode alike. If a future wheel has the security plugins, the first test
fails, and it is time to write the real enclave test (two keyed nodes talk, one without keys
cannot) and update README "Security (SROS2)".
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

NO_SECURITY = "This Fast DDS version doesn't have the security libraries"

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules><domain_rule>
    <domains><id_range><min>0</min><max>232</max></id_range></domains>
    <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
    <enable_join_access_control>true</enable_join_access_control>
    <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
    <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
    <rtps_protection_kind>SIGN</rtps_protection_kind>
    <topic_access_rules><topic_rule>
      <topic_expression>*</topic_expression>
      <enable_discovery_protection>true</enable_discovery_protection>
      <enable_liveliness_protection>true</enable_liveliness_protection>
      <enable_read_access_control>true</enable_read_access_control>
      <enable_write_access_control>true</enable_write_access_control>
      <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
      <data_protection_kind>ENCRYPT</data_protection_kind>
    </topic_rule></topic_access_rules>
  </domain_rule></domain_access_rules>
</dds>
"""

PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions><grant name="{enclave}">
    <subject_name>CN={cn}</subject_name>
    <validity><not_before>2020-01-01T00:00:00</not_before><not_after>2040-01-01T00:00:00</not_after></validity>
    <allow_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <publish><topics><topic>*</topic></topics></publish>
      <subscribe><topics><topic>*</topic></topics></subscribe>
    </allow_rule>
    <default>DENY</default>
  </grant></permissions>
</dds>
"""


def openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_keystore(root: Path, enclaves: list[str]) -> Path:
    """An SROS2-layout keystore: one CA for identity and permissions, one enclave per name."""
    ks = root / "keystore"
    for d in ("public", "private", "enclaves"):
        (ks / d).mkdir(parents=True)
    openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", "private/ca.key.pem", cwd=ks)
    openssl(
        "req",
        "-x509",
        "-new",
        "-key",
        "private/ca.key.pem",
        "-out",
        "public/ca.cert.pem",
        "-days",
        "30",
        "-subj",
        "/CN=platoon_ros test CA",
        cwd=ks,
    )
    for name in ("identity_ca", "permissions_ca"):
        shutil.copy(ks / "public/ca.cert.pem", ks / f"public/{name}.cert.pem")
    (ks / "enclaves/governance.xml").write_text(GOVERNANCE)
    openssl(
        "smime",
        "-sign",
        "-text",
        "-in",
        "governance.xml",
        "-out",
        "governance.p7s",
        "-signer",
        "../public/ca.cert.pem",
        "-inkey",
        "../private/ca.key.pem",
        cwd=ks / "enclaves",
    )
    for enclave in enclaves:
        d = ks / "enclaves" / enclave.strip("/")
        d.mkdir(parents=True)
        cn = enclave.strip("/").replace("/", "_")
        openssl("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", "key.pem", cwd=d)
        openssl("req", "-new", "-key", "key.pem", "-out", "req.csr", "-subj", f"/CN={cn}", cwd=d)
        openssl(
            "x509",
            "-req",
            "-in",
            "req.csr",
            "-CA",
            str(ks / "public/ca.cert.pem"),
            "-CAkey",
            str(ks / "private/ca.key.pem"),
            "-CAcreateserial",
            "-out",
            "cert.pem",
            "-days",
            "30",
            cwd=d,
        )
        for name in ("identity_ca", "permissions_ca"):
            shutil.copy(ks / "public/ca.cert.pem", d / f"{name}.cert.pem")
        shutil.copy(ks / "enclaves/governance.p7s", d / "governance.p7s")
        (d / "permissions.xml").write_text(PERMISSIONS.format(enclave=enclave, cn=cn))
        openssl(
            "smime",
            "-sign",
            "-text",
            "-in",
            "permissions.xml",
            "-out",
            "permissions.p7s",
            "-signer",
            str(ks / "public/ca.cert.pem"),
            "-inkey",
            str(ks / "private/ca.key.pem"),
            cwd=d,
        )
        openssl("verify", "-CAfile", str(ks / "public/ca.cert.pem"), "cert.pem", cwd=d)
    return ks


NODE = textwrap.dedent("""
    import rclpy
    try:
        rclpy.init()
        node = rclpy.create_node("secure_talker")
        print("CREATED", flush=True)
    except Exception as err:
        print("FAILED", str(err).replace(chr(10), " "), flush=True)
""")


def create_node(env_extra: dict) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_SECURITY")}
    from platoon_ros.ros import domain

    with domain.acquire() as lease:  # held for the node's whole life
        env.update(ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **env_extra)
        proc = subprocess.run([sys.executable, "-c", NODE], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


@pytest.fixture(scope="module")
def keystore(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed (apt-get install openssl)")
    return make_keystore(tmp_path_factory.mktemp("sros2"), ["/talker", "/listener"])


@pytest.mark.parametrize("strategy", ["Enforce", "Permissive"])
def test_the_wheels_fast_dds_has_no_security_plugins(keystore, strategy):
    out = create_node(
        {
            "ROS_SECURITY_ENABLE": "true",
            "ROS_SECURITY_STRATEGY": strategy,
            "ROS_SECURITY_KEYSTORE": str(keystore),
            "ROS_SECURITY_ENCLAVE_OVERRIDE": "/talker",
        }
    )
    assert out.startswith("FAILED") and NO_SECURITY in out, out


def test_enforce_without_an_enclave_refuses_to_start(keystore):
    out = create_node(
        {
            "ROS_SECURITY_ENABLE": "true",
            "ROS_SECURITY_STRATEGY": "Enforce",
            "ROS_SECURITY_KEYSTORE": str(keystore),
            "ROS_SECURITY_ENCLAVE_OVERRIDE": "/nobody",
        }
    )
    assert out.startswith("FAILED") and "enclaves/nobody' does not exist" in out, out


def test_permissive_without_an_enclave_runs_unsecured(keystore):
    """Permissive mode falls back to plain DDS when it finds no enclave: never use it to mean 'secure'."""
    out = create_node(
        {
            "ROS_SECURITY_ENABLE": "true",
            "ROS_SECURITY_STRATEGY": "Permissive",
            "ROS_SECURITY_KEYSTORE": str(keystore),
            "ROS_SECURITY_ENCLAVE_OVERRIDE": "/nobody",
        }
    )
    assert out == "CREATED", out
