"""Pinocchio's RR model against the closed-form planar two-link expressions, and the plant."""

import math

import numpy as np
import pytest

from dualtele.config import DEFAULT_DEVICE, DEFAULT_SLAVE_ARM, Arm
from dualtele.devices import rr
from dualtele.devices.arm import ArmModel

ARMS = [
    Arm(link_lengths=(0.5, 0.4), link_masses=(2.0, 1.2), link_inertias=(0.04, 0.016), home=(0.4, 1.6)),
    Arm(link_lengths=(0.135, 0.135), link_masses=(0.045, 0.035), link_inertias=(7e-5, 5e-5),
        com_fraction=(0.4, 0.6), rotor_inertias=(1.2e-4, 0.6e-4), home=(0.35, 1.9), gravity=True),
]


def closed_form(a: Arm, q, qd):
    l1, l2 = a.link_lengths
    m1, m2 = a.link_masses
    i1, i2 = a.link_inertias
    c1, c2 = a.com_fraction[0] * l1, a.com_fraction[1] * l2
    r1, r2 = a.rotor_inertias
    cq2, sq2 = math.cos(q[1]), math.sin(q[1])
    M11 = m1 * c1**2 + i1 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cq2) + i2 + r1
    M12 = m2 * (c2**2 + l1 * c2 * cq2) + i2
    M22 = m2 * c2**2 + i2 + r2
    hh = m2 * l1 * c2 * sq2
    cor = np.array([-hh * (2 * qd[0] * qd[1] + qd[1] ** 2), hh * qd[0] ** 2])
    g = 9.81 if a.gravity else 0.0
    grav = np.array([(m1 * c1 + m2 * l1) * g * math.cos(q[0]) + m2 * c2 * g * math.cos(q[0] + q[1]),
                     m2 * c2 * g * math.cos(q[0] + q[1])])
    tip = np.array([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]),
                    l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])
    J = np.array([[-l1 * math.sin(q[0]) - l2 * math.sin(q[0] + q[1]), -l2 * math.sin(q[0] + q[1])],
                  [l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]), l2 * math.cos(q[0] + q[1])]])
    return np.array([[M11, M12], [M12, M22]]), cor + grav, tip, J


@pytest.mark.parametrize("arm", ARMS)
def test_mass_matrix_and_coriolis_match_closed_form(arm):
    model = ArmModel(arm)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = np.array(arm.home) + rng.uniform(-0.5, 0.5, 2)
        qd = rng.uniform(-2, 2, 2)
        t = model.terms(q, qd)
        M, h, tip, J = closed_form(arm, q, qd)
        # both are exact expressions of the same rigid-body model: agreement to rounding
        np.testing.assert_allclose(t.M, M, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(t.h, h, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(t.x + model.tip_home, tip, atol=1e-12)
        np.testing.assert_allclose(t.J, J, atol=1e-12)
        # Jdot qd: derivative of J along the motion, by central differences (O(eps^2) ~ 1e-8)
        eps = 1e-6
        Jp = closed_form(arm, q + eps * qd, qd)[3]
        Jm = closed_form(arm, q - eps * qd, qd)[3]
        np.testing.assert_allclose(t.Jdqd, (Jp - Jm) / (2 * eps) @ qd, atol=1e-6)


def _kinetic(tm, qd):
    M = tm[rr.T_M:rr.T_M + 4].reshape(2, 2)
    return 0.5 * qd @ M @ qd


@pytest.mark.parametrize("dynamics", ["auto", "pinocchio"])
def test_free_arm_conserves_energy_without_gravity(dynamics):
    """Unforced, undamped and without gravity the kinetic energy stays constant (integrator
    check), with the closed-form terms and with Pinocchio's between the substeps."""
    from dualtele.config import Environment, Slave, Timing
    from dualtele.devices import plant
    from dualtele.devices.sim import SimSlaveRobot

    arm = ARMS[0].model_copy(update={"dynamics": dynamics})
    robot = SimSlaveRobot(Slave(arm=arm), Environment(M_e=0.0, B_e=0.0, K_e=0.0),
                          Timing(Ts=1e-3, duration=1.0, substeps=10), np.random.default_rng(0))
    assert (robot.coef is not None) == (dynamics == "auto")
    robot.st[plant.PS.qd:plant.PS.qd + 2] = [1.0, -0.5]
    robot._terms()
    e0 = _kinetic(robot.tm, robot.st[plant.PS.qd:plant.PS.qd + 2])
    for _ in range(1000):       # 1 s at 1 kHz in 10 substeps each
        robot.advance()
    e1 = _kinetic(robot.tm, robot.st[plant.PS.qd:plant.PS.qd + 2])
    # semi-implicit Euler at 1e-4 s keeps the energy of this smooth motion within 0.5%
    assert abs(e1 - e0) / e0 < 5e-3


@pytest.mark.parametrize("arm", ARMS + [DEFAULT_DEVICE, DEFAULT_SLAVE_ARM])
def test_closed_form_coefficients_read_off_pinocchio_reproduce_it(arm):
    """The compiled tick's arm terms: coefficients measured on the Pinocchio model at start-up
    reproduce M, h, J, Jdot qd and the tip position to 1e-10 at random states."""
    model = ArmModel(arm)
    c = rr.derive(model)
    assert c is not None
    assert rr.max_disagreement(model, c, n=500, seed=7) < 1e-10


def test_an_arm_the_closed_form_does_not_cover_falls_back_to_pinocchio():
    """A Pinocchio model off the closed form's assumptions (gravity not along -y; a centre
    of mass off the link axis): `derive` says so, and the devices call Pinocchio instead."""
    import pinocchio as pin
    tilted = ArmModel(ARMS[1])
    tilted.model.gravity.linear = np.array([3.0, -9.0, 0.0])
    assert rr.derive(tilted) is None
    offset = ArmModel(ARMS[0])
    inert = offset.model.inertias[2]
    offset.model.inertias[2] = pin.Inertia(inert.mass, np.array([0.2, 0.05, 0.0]), inert.inertia)
    assert rr.derive(offset) is None


def test_inverse_kinematics_round_trip():
    model = ArmModel(ARMS[0])
    for p in ([0.02, -0.03], [0.0, 0.0], [-0.05, 0.04]):
        q = model.inverse_kinematics(np.array(p))
        np.testing.assert_allclose(model.position(q) - model.tip_home, p, atol=1e-12)
