"""SITL instance numbers: ports, and leases no two launchers share (tools.ardupilot.allocation).

Leases here use a private lock directory and high instance numbers, so they never meet a real
launcher's; the port check is faked where a test is about the locks. Leases across processes:
tests/unit/tools/test_ardupilot_launcher.py.
"""

from __future__ import annotations

import socket

import pytest

from tools.ardupilot.allocation import (
    MAX_INSTANCE,
    InstancePorts,
    NoFreeInstanceError,
    lease_instance,
    ports_free,
)

FIRST = 900  # ports 14760..: away from instance 0..9 a real fleet uses


def _all_free(ports):
    return True


def test_ports_of_an_instance():
    p = InstancePorts(3)
    assert (p.serial0, p.serial1, p.serial2, p.rc_in) == (5790, 5792, 5793, 5531)
    assert p.tcp == (5790, 5792, 5793) and p.udp == (5531,)
    assert InstancePorts(MAX_INSTANCE).serial2 < 20000
    with pytest.raises(ValueError):
        InstancePorts(-1)


def test_a_held_number_is_skipped_and_given_back_on_release(tmp_path):
    a = lease_instance(FIRST, lock_dir=tmp_path, check_ports=_all_free)
    b = lease_instance(FIRST, lock_dir=tmp_path, check_ports=_all_free)
    assert (a.instance, b.instance) == (FIRST, FIRST + 1)
    a.release()
    assert not a.held
    with lease_instance(FIRST, lock_dir=tmp_path, check_ports=_all_free) as c:
        assert c.instance == FIRST
    b.release()
    b.release()  # idempotent


def test_a_number_with_a_taken_port_is_skipped(tmp_path):
    taken = InstancePorts(FIRST)
    with socket.socket() as s:
        s.bind(("127.0.0.1", taken.serial1))
        s.listen()
        assert not ports_free(taken)
        with lease_instance(FIRST, lock_dir=tmp_path) as lease:
            assert lease.instance > FIRST
            assert ports_free(lease.ports)


def test_a_taken_udp_port_counts_too(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", InstancePorts(FIRST).rc_in))
        assert not ports_free(InstancePorts(FIRST))


def test_none_free_in_the_range(tmp_path):
    with lease_instance(FIRST, FIRST, lock_dir=tmp_path, check_ports=_all_free):
        with pytest.raises(NoFreeInstanceError, match=f"{FIRST}..{FIRST}"):
            lease_instance(FIRST, FIRST, lock_dir=tmp_path, check_ports=_all_free)
