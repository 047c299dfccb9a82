"""The systemd unit: verifies, scores <= 3.0 offline, and carries the settings the service needs."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "systemd" / "rgs-edge.service"
UDEV = REPO / "deploy" / "udev" / "80-rgs-edge-sensors.rules"


def _unit() -> dict[str, list[str]]:
    """[Service] keys -> all their values (systemd allows repeated keys)."""
    values: dict[str, list[str]] = {}
    section = None
    for raw in UNIT.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        values.setdefault(f"{section}.{key}", []).append(value)
    return values


def _seconds(text: str) -> float:
    units = {"s": 1, "sec": 1, "min": 60, "m": 60, "h": 3600, "ms": 1e-3}
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([a-z]*)", text.strip())
    assert m, text
    return float(m.group(1)) * units[m.group(2) or "s"]


def test_unit_settings():
    u = _unit()
    one = lambda k: u[f"Service.{k}"][-1]  # noqa: E731
    assert one("Type") == "notify" and one("NotifyAccess") == "main"
    assert one("Restart") == "on-failure"
    assert one("User") not in ("", "root", "0") and one("Group") == "rgs-edge"
    for key, val in [("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes"),
                     ("PrivateTmp", "yes"), ("DevicePolicy", "closed")]:
        assert one(key) == val, key
    assert u["Service.ReadWritePaths"] == ["/var/lib/rgs-edge"]
    assert _seconds(one("TimeoutStartSec")) >= 600  # TensorRT engine builds take minutes
    assert 2 <= _seconds(one("WatchdogSec")) <= 60
    exec_start = one("ExecStart")
    assert " service " in exec_start and "--data-dir /var/lib/rgs-edge" in exec_start


def test_udev_rule_grants_the_service_group():
    rules = [ln for ln in UDEV.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    assert any('ATTRS{idVendor}=="03e7"' in r for r in rules)  # OAK-D / Myriad X
    assert any('ATTRS{idVendor}=="8086"' in r for r in rules)  # RealSense
    group = _unit()["Service.Group"][-1]
    assert all(f'GROUP="{group}"' in r and 'MODE="0660"' in r for r in rules)


@pytest.fixture(scope="module")
def analyze():
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze not installed (apt-get install -y systemd)")
    return exe


def test_systemd_analyze_verify(analyze):
    r = subprocess.run([analyze, "verify", str(UNIT)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr + r.stdout


def test_security_exposure_at_most_3(analyze):
    r = subprocess.run(["bash", str(REPO / "deploy/jetson/verify_unit.sh"), str(UNIT)],
                       capture_output=True, text=True, timeout=120)
    print(r.stdout)
    m = re.search(r"Overall exposure level for rgs-edge.service: (\d+\.\d+)", r.stdout)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) <= 3.0
    assert r.returncode == 0, r.stderr


def test_exec_start_is_accepted_by_the_cli():
    """The unit's ExecStart arguments parse with the real CLI (no typo reaches the robot)."""
    import shlex

    from rgs_edge.cli import build_parser

    argv = shlex.split(_unit()["Service.ExecStart"][-1])
    assert argv[0] == "/usr/bin/env" and argv[1].endswith("/bin/rgs-edge")
    args = build_parser().parse_args(argv[2:])
    assert args.cmd == "service" and str(args.data_dir) == "/var/lib/rgs-edge"
    assert args.profile == "/etc/rgs-edge/profile.yaml"


def test_unit_keeps_depthai_on_usb():
    """AF_INET is denied: depthai must not search for PoE devices over TCP."""
    env = _unit()["Service.Environment"]
    assert "DEPTHAI_PROTOCOL=usb" in env
    assert "AF_INET" not in _unit()["Service.RestrictAddressFamilies"][-1].split()


def _dropin_lines() -> list[str]:
    r = subprocess.run(["bash", str(REPO / "deploy/jetson/metrics_dropin.sh")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return [ln for ln in r.stdout.splitlines() if ln and not ln.startswith("#")]


def test_metrics_dropin_opens_the_loopback_only():
    lines = _dropin_lines()
    assert lines[0] == "[Service]"
    fams = [ln.split("=", 1)[1].split() for ln in lines if ln.startswith("RestrictAddressFamilies=")]
    assert fams == [["AF_INET", "AF_INET6"]]
    assert [ln for ln in lines if ln.startswith("IPAddress")] == ["IPAddressAllow=localhost"]
    assert _unit()["Service.IPAddressDeny"] == ["any"]  # everything else stays denied
    install = (REPO / "deploy/jetson/install.sh").read_text()
    assert "metrics_dropin.sh" in install and "service.metrics_port" in install


def test_unit_with_the_metrics_dropin_verifies_and_scores_at_most_3(analyze, tmp_path):
    dropin = tmp_path / "20-metrics-loopback.conf"
    dropin.write_text("\n".join(_dropin_lines()) + "\n")
    r = subprocess.run(["bash", str(REPO / "deploy/jetson/verify_unit.sh"), str(UNIT), str(dropin)],
                       capture_output=True, text=True, timeout=120)
    print(r.stdout)
    m = re.search(r"Overall exposure level for rgs-edge.service: (\d+\.\d+)", r.stdout)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) <= 3.0 and r.returncode == 0, r.stderr
    assert "IPAddressDeny=" in r.stdout  # the allow list is what the score now counts
