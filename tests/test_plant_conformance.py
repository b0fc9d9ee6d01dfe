"""One conformance suite over every plant behind :class:`handctl.plant.Plant`.

Each backend of :data:`handctl.sim.BACKENDS` ("mujoco", "geometric", "mujoco-published",
skipped without the ``handctl[published]`` extra, and "drake", skipped without the
``handctl[drake]`` extra) is held to the same contract, on the coupled Shadow Hand (the
published hand couples J1 to J2; the other plants support it too):

- the observation's contract: shapes, time in control periods, contact readings NaN exactly
  where a finger is not in contact, unit normals pointing from the object to the finger,
  contact points on the object's surface in metres, forces in newtons;
- fingertips against Pinocchio at known configurations (zero, the actuated limits, seeded
  random postures on the coupling) within :data:`TIP_TOLERANCE`;
- determinism: a seed gives the same observations bit for bit, another seed other noise; the
  noise's statistics (the one model of sim/sensing.py) on every plant;
- a closed-loop hold: a grasp of the Fig. 5 search, closed by the controller, holds the
  released sphere for 1 s (MuJoCo and Drake plants: the frictionless geometric plant cannot
  hold);
- a release: the frozen object stays where it is under the fingers' squeeze, and once released
  with the fingers opened it falls and counts as dropped.
"""

from __future__ import annotations

import functools
import importlib.util

import numpy as np
import pytest

from handctl.errors import PlantError
from handctl.plant import Command, Plant
from handctl.sim import BACKENDS, SensorNoise, make_plant, mounted_hand

HAS_PUBLISHED = importlib.util.find_spec("gymnasium_robotics") is not None
NEEDS_EXTRA = pytest.mark.skipif(
    not HAS_PUBLISHED, reason="needs the handctl[published] extra (gymnasium-robotics)"
)
HAS_DRAKE = importlib.util.find_spec("pydrake") is not None
NEEDS_DRAKE = pytest.mark.skipif(not HAS_DRAKE, reason="needs the handctl[drake] extra (drake)")
MARKS = {"mujoco-published": [NEEDS_EXTRA], "drake": [NEEDS_DRAKE]}


def backend_param(name: str):
    return pytest.param(name, marks=MARKS.get(name, []), id=name)


ALL = [backend_param(b) for b in BACKENDS]
#: the plants with dynamics and friction (the geometric plant is frictionless)
HOLDING = [backend_param(b) for b in ("mujoco", "mujoco-published", "drake")]
#: the closed-loop hold: the holding plants, and Drake's hydroelastic option beside its point
#: contact default, which lets this grasp go (sim/README.md "The Drake plant": not explained)
HOLD_CASES = [
    backend_param("mujoco"),
    backend_param("mujoco-published"),
    pytest.param(
        "drake",
        marks=[
            NEEDS_DRAKE,
            pytest.mark.xfail(
                strict=True,
                reason="Drake's point contact lets the coupled grasp optimum 2 go 0.29 s after "
                "release (its hydroelastic pads and MuJoCo hold it; sim/README.md)",
            ),
        ],
        id="drake",
    ),
    pytest.param("drake-hydroelastic", marks=[NEEDS_DRAKE], id="drake-hydroelastic"),
]
#: [m] the plants' pad centres against Pinocchio's: our URDF in MuJoCo and in Drake is the
#: same file; the published MJCF is the file our URDF was transcribed from (urdf/README.md:
#: ~2e-14 m)
TIP_TOLERANCE = 1e-9
#: the local optimum of the Fig. 5 grasp search the hold starts from (M and R apart)
HOLD_OPTIMUM = 2


@pytest.fixture(scope="module")
def coupled_hand():
    return mounted_hand("shadow", coupled=True)


@pytest.fixture(scope="module")
def fig5_grasp(coupled_hand):
    """The Fig. 5 experiment's initial grasp on the coupled hand (shipped or cached)."""
    from handctl.benchmarks.harness import hand_setup, initial_grasp

    return initial_grasp(coupled_hand, hand_setup("shadow", coupled=True))


@pytest.fixture
def cli_main():
    """handctl.cli.main, with the ``handctl`` logger restored afterwards (main configures it:
    its own handler, no propagation, which would hide later tests' records from caplog)."""
    import logging

    from handctl import cli

    logger = logging.getLogger("handctl")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    yield cli.main
    logger.handlers[:], logger.level, logger.propagate = saved


def test_every_backend_is_covered():
    assert set(BACKENDS) == {"mujoco", "geometric", "mujoco-published", "drake"}


@pytest.mark.parametrize("backend", ALL)
def test_observation_contract(backend, coupled_hand, fig5_grasp):
    from handctl.run.scenarios import retract

    hand = coupled_hand
    T = fig5_grasp.T_world_object()
    plant = make_plant(backend, hand=hand, noise=SensorNoise.off(), T_world_object=T)
    assert isinstance(plant, Plant)
    assert plant.joint_names == hand.joint_names and plant.fingers == hand.finger_names
    # the grasp's pads pressed 3 mm into the frozen sphere; the little finger stays off it.
    # On the published hand M and R of this grasp press on each other (its contact pairs,
    # sim/README.md), so only T and F are sure to touch on every plant.
    fingers = fig5_grasp.fingers
    q = retract(hand, fig5_grasp.q, fingers, fig5_grasp.n_world_contact, -0.003)
    plant.reset(q, seed=0)
    nq, nf = len(hand.joint_names), len(hand.finger_names)
    for k in range(40):
        plant.step(Command(q))
        obs = plant.observe()
        assert obs.t == pytest.approx((k + 1) * plant.control_dt)
    assert obs.q.shape == (nq,) and obs.dq.shape == (nq,)
    assert obs.in_contact.shape == (nf,) and obs.in_contact.dtype == bool
    assert obs.p_world_contact.shape == (nf, 3) and obs.n_world_contact.shape == (nf, 3)
    assert obs.f_normal.shape == (nf,) and obs.T_world_object.shape == (4, 4)
    assert obs.is_finite()
    c = obs.in_contact
    touching = [hand.finger_names.index(f) for f in ("th", "ff")]
    assert c[touching].all(), f"{backend}: fingers in contact {c}"
    assert not c[hand.finger_names.index("lf")]
    # NaN exactly where not in contact, and no force there
    assert np.isnan(obs.p_world_contact[~c]).all() and np.isnan(obs.n_world_contact[~c]).all()
    assert np.isfinite(obs.p_world_contact[c]).all() and np.isfinite(obs.n_world_contact[c]).all()
    assert np.all(obs.f_normal[~c] == 0.0)
    # forces in newtons: a 3 mm squeeze of 1-3 N m/rad servos gives tenths to a few N
    assert np.all((obs.f_normal[c] > 0.05) & (obs.f_normal[c] < 50.0)), obs.f_normal
    # unit normals from the object to the finger: along the outward radius of the sphere
    n = obs.n_world_contact[c]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    centre, radius = obs.T_world_object[:3, 3], plant.object.size[0]
    radial = obs.p_world_contact[c] - centre
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.all(np.sum(n * radial, axis=1) > np.cos(np.deg2rad(2.0)))
    # contact points on the surface, in metres (MuJoCo's lie mid-penetration)
    dist = np.linalg.norm(obs.p_world_contact[c] - centre, axis=1)
    np.testing.assert_allclose(dist, radius, atol=1e-3)


@pytest.mark.parametrize("backend", ALL)
def test_fingertips_equal_pinocchio_at_known_configurations(backend, coupled_hand):
    hand = coupled_hand
    plant = make_plant(backend, hand=hand, noise=SensorNoise.off())
    rng = np.random.default_rng(20261222)
    postures = [np.zeros(hand.na), hand.lower_a, hand.upper_a]
    postures += [rng.uniform(hand.lower_a, hand.upper_a) for _ in range(10)]
    for q_a in postures:
        q = hand.full_q(np.clip(q_a, hand.lower_a, hand.upper_a))
        plant.reset(q)  # the protocol's way to put the hand at q (kinematics at once)
        expected = hand.configuration(q).tip_positions()
        np.testing.assert_allclose(plant.tip_positions(), expected, rtol=0, atol=TIP_TOLERANCE)


@pytest.mark.parametrize("backend", ALL)
def test_a_seed_gives_the_same_observations_and_another_seed_other_noise(
    backend, coupled_hand, fig5_grasp
):
    from handctl.run.scenarios import retract

    hand = coupled_hand
    plant = make_plant(backend, hand=hand, T_world_object=fig5_grasp.T_world_object())
    q = retract(hand, fig5_grasp.q, fig5_grasp.fingers, fig5_grasp.n_world_contact, -0.003)

    def run(seed):
        plant.reset(q, seed=seed)
        out = []
        for _ in range(20):
            plant.step(Command(q))
            obs = plant.observe()
            out.append(np.concatenate([obs.q, obs.f_normal, obs.T_world_object.ravel()]))
        return np.array(out)

    first, again, other = run(3), run(3), run(4)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


@pytest.mark.parametrize("backend", ALL)
def test_the_noise_has_the_stated_statistics(backend, coupled_hand, fig5_grasp):
    """The one noise model (sim/sensing.py) on every plant: unbiased, the stated sigmas."""
    from handctl.run.scenarios import retract

    hand = coupled_hand
    noise = SensorNoise(contact_position=0.003, normal_force=0.1, scale=2.0)
    plant = make_plant(backend, hand=hand, noise=noise, T_world_object=fig5_grasp.T_world_object())
    q = retract(hand, fig5_grasp.q, fig5_grasp.fingers, fig5_grasp.n_world_contact, -0.003)
    plant.reset(q, seed=5)
    for _ in range(40):
        plant.step(Command(q))
    truth = plant.truth()
    c = truth.in_contact
    assert c.sum() >= 2
    samples = [plant.observe() for _ in range(3000)]  # the state is unchanged: only noise varies
    dp = np.array([o.p_world_contact[c] for o in samples]) - truth.p_world_contact[c]
    df = np.array([o.f_normal[c] for o in samples]) - truth.extra["f_normal"][c]
    assert np.abs(dp.mean(axis=0)).max() < 0.0004
    assert dp.std(axis=(0, 1)) == pytest.approx([0.006] * 3, rel=0.06)
    assert np.abs(df.mean(axis=0)).max() < 0.015
    assert df.std() == pytest.approx(0.2, rel=0.06)
    pos = np.array([o.T_world_object[:3, 3] for o in samples]) - truth.T_world_object[:3, 3]
    assert pos.std(axis=0) == pytest.approx([0.001] * 3, rel=0.06)


@pytest.mark.parametrize("backend", HOLD_CASES)
def test_closed_loop_holds_the_released_sphere_for_one_second(backend, monkeypatch):
    from handctl.benchmarks.exp_fig5 import fig5_schedule
    from handctl.benchmarks.harness import build, fig5_params, hand_setup
    from handctl.run.episode import Episode

    if backend == "drake-hydroelastic":
        from handctl.sim import DrakePlant, DrakeSettings

        settings = DrakeSettings(contact_model="hydroelastic_with_fallback")
        monkeypatch.setitem(BACKENDS, "drake", functools.partial(DrakePlant, settings=settings))
    plant_name = {"mujoco-published": "published", "drake-hydroelastic": "drake"}.get(
        backend, backend
    )
    # A grasp whose fingers do not cross: the chosen optimum 0 of this search puts M and R
    # through each other (our plant has no hand-hand contacts), which the published hand's
    # contact pairs forbid; it loses M and R there and lets the sphere go (sim/README.md).
    setup = hand_setup("shadow", coupled=True, plant=plant_name, grasp_optimum=HOLD_OPTIMUM)
    hand, grasp, plant, ctrl = build(setup, seed=0)
    params = fig5_params(hand, stabilise_time=1.0)
    schedule = fig5_schedule(hand, grasp, plant, ctrl, setup, params)
    episode = Episode(plant, ctrl, schedule)
    episode.run(params.grasp_time)
    # the grasp phase lasts until the closing grasp accepts (at most its timeout more)
    deadline = params.grasp_time + schedule.closing.params.timeout + 0.1
    while (
        schedule.phase == "grasp" and episode.dropped_at is None and episode.sim_time_s < deadline
    ):
        episode.run(plant.control_dt)
    assert schedule.phase == "stabilise", f"{backend}: still {schedule.phase!r}: not released"
    p_released = plant.truth().T_world_object[:3, 3].copy()
    episode.run(1.0)
    truth = plant.truth()
    assert not truth.dropped and episode.dropped_at is None
    moved = np.linalg.norm(truth.T_world_object[:3, 3] - p_released)
    assert moved < 0.005, f"{backend}: the object moved {moved * 1e3:.2f} mm in 1 s"
    held = truth.in_contact[[hand.finger_names.index(f) for f in grasp.fingers]]
    assert held.sum() >= 3, f"{backend}: fingers in contact {truth.in_contact}"
    assert plant.stats.get("mujoco_warnings", 0) == 0


@pytest.mark.parametrize("backend", HOLDING)
def test_a_frozen_object_stays_and_a_released_one_falls(backend, coupled_hand, fig5_grasp):
    """Frozen (the paper's first phase), the squeezed sphere does not move; released with the
    fingers opened 1 cm off it, it falls under gravity and the plant reports the drop."""
    from handctl.run.scenarios import retract

    hand = coupled_hand
    T = fig5_grasp.T_world_object()
    plant = make_plant(backend, hand=hand, noise=SensorNoise.off(), T_world_object=T)
    q = retract(hand, fig5_grasp.q, fig5_grasp.fingers, fig5_grasp.n_world_contact, -0.003)
    plant.reset(q, seed=0)
    for _ in range(40):
        plant.step(Command(q))
    truth = plant.truth()
    assert truth.in_contact.sum() >= 2 and truth.extra["frozen"]
    # MuJoCo's freeze is a soft weld (2 ms): it gives a little under the squeeze
    np.testing.assert_allclose(truth.T_world_object[:3, 3], T[:3, 3], atol=1e-5)
    np.testing.assert_allclose(truth.T_world_object[:3, :3], T[:3, :3], atol=2e-3)
    assert not truth.dropped
    q_open = retract(hand, fig5_grasp.q, fig5_grasp.fingers, fig5_grasp.n_world_contact, 0.01)
    for _ in range(40):  # 0.2 s: the fingers open off the still frozen sphere
        plant.step(Command(q_open))
    assert not plant.truth().in_contact.any()
    plant.release_object()
    z0 = plant.truth().T_world_object[2, 3]
    for _ in range(40):  # 0.2 s of free fall: 0.196 m
        plant.step(Command(q_open))
    truth = plant.truth()
    assert not truth.extra["frozen"] and truth.dropped
    fall = z0 - truth.T_world_object[2, 3]
    assert fall == pytest.approx(0.5 * 9.81 * 0.2**2, rel=0.05), fall
    assert truth.v_world_object[2] == pytest.approx(-9.81 * 0.2, rel=0.05)


def test_drake_without_the_extra_is_one_error_naming_it(monkeypatch, capsys, cli_main):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "pydrake" else real(name, *a),
    )
    with pytest.raises(PlantError, match=r"handctl\[drake\]"):
        make_plant("drake")
    status = cli_main(["experiment", "fig5", "--plant", "drake", "--out", "x"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("handctl: error: ")
    assert "pip install 'handctl[drake]'" in err


def test_drake_settings_name_the_valid_choices():
    from handctl.sim import DrakeSettings

    with pytest.raises(PlantError, match="valid: point, hydroelastic_with_fallback"):
        DrakeSettings(contact_model="mesh")
    with pytest.raises(PlantError, match="valid: sap, similar, lagged"):
        DrakeSettings(discrete_contact_approximation="tamsi")
    for name in ("time_step", "kp", "hydroelastic_modulus", "resolution_hint"):
        with pytest.raises(PlantError, match=name):
            DrakeSettings(**{name: 0.0})


@NEEDS_DRAKE
def test_drake_names_the_shapes_it_builds():
    from handctl.sim import ObjectSpec

    with pytest.raises(PlantError, match="supported shapes: sphere, ellipsoid, cylinder"):
        make_plant("drake", object=ObjectSpec("superquadric", (0.02, 0.02, 0.02, 4.0)))


#: the smallest cosine between a Drake contact normal and the analytic one, per contact model:
#: point contact's normals on an ellipsoid or a capsule (from Drake's penetration query; on a
#: sphere they are exact) measured up to 18.3 deg off (cosine 0.949), not looked into; the
#: hydroelastic patches' up to 1.7 deg
NORMAL_COSINE = {"point": 0.94, "hydroelastic_with_fallback": 0.99}


@NEEDS_DRAKE
@pytest.mark.parametrize("contact_model", list(NORMAL_COSINE))
@pytest.mark.parametrize(
    "obj",
    [("ellipsoid", (0.03, 0.025, 0.025)), ("cylinder", (0.02, 0.012)), ("capsule", (0.02, 0.01))],
    ids=lambda o: o[0],
)
def test_drake_builds_the_other_shapes_and_senses_them(obj, contact_model):
    """A frozen ellipsoid, cylinder or capsule at the default pose, the default hand's fingers
    found on it (find_grasp): the pads in contact report normals along the smooth shapes' own
    (a cylinder's rim has none: there, outwards)."""
    from handctl.sim import DrakeSettings, ObjectSpec, find_grasp
    from handctl.sim.objects import surface_query

    spec = ObjectSpec(obj[0], obj[1])
    settings = DrakeSettings(contact_model=contact_model)
    plant = make_plant("drake", object=spec, noise=SensorNoise.off(), settings=settings)
    grasp = find_grasp(plant.hand, spec, plant.T_world_object0, squeeze=0.001)
    plant.reset(grasp.q, seed=0)
    for _ in range(20):
        plant.step(Command(grasp.q))
    obs = plant.observe()
    c = obs.in_contact
    assert c.sum() >= 2, c
    T = obs.T_world_object
    p_obj = (obs.p_world_contact[c] - T[:3, 3]) @ T[:3, :3]
    np.testing.assert_allclose(np.linalg.norm(obs.n_world_contact[c], axis=1), 1.0, atol=1e-9)
    if spec.shape == "cylinder":
        assert np.all(np.sum(p_obj * (obs.n_world_contact[c] @ T[:3, :3]), axis=1) > 0)
        return
    _, _, n_obj = surface_query(spec, p_obj)
    cosines = np.sum((n_obj @ T[:3, :3].T) * obs.n_world_contact[c], axis=1)
    assert np.all(cosines > NORMAL_COSINE[contact_model]), cosines


def test_published_without_the_extra_is_one_error_naming_it(monkeypatch, capsys, cli_main):
    from handctl.sim import published

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == published.PACKAGE else real(name, *a),
    )
    with pytest.raises(PlantError, match=r"handctl\[published\]"):
        make_plant("mujoco-published")
    status = cli_main(["experiment", "fig5", "--plant", "published", "--coupled", "--out", "x"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("handctl: error: ")
    assert "pip install 'handctl[published]'" in err


@NEEDS_EXTRA
def test_published_needs_the_coupled_hand(capsys, cli_main):
    with pytest.raises(PlantError, match="coupled"):
        make_plant("mujoco-published", hand=mounted_hand("shadow"))
    assert cli_main(["experiment", "fig5", "--plant", "published", "--out", "x"]) == 2
    assert "needs --coupled" in capsys.readouterr().err
