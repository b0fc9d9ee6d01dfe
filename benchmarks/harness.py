"""What every experiment sets up: the mounted hand, the initial grasp, the plant and the controller.

The plant knows the object (shape, size, mass, friction); the controller is given only the hand
model, the initial joint targets and the directions to approach the contacts from (the paper
assumes "desired grasp points are known"). Nothing of the object crosses to the controller.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.controller.slip import SlipParams
from handctl.errors import ExperimentError
from handctl.model.hand import HandModel, R_base_hand, fingers_by_role
from handctl.model.synthesis import (
    GraspSynthesisParams,
    SphereGrasp,
    grasp_optima,
    perturbed_grasp,
    synthesize_sphere_grasp,
)
from handctl.planning.closing import ClosingParams
from handctl.run.scenarios import Fig5Params, retract

#: the Fig. 5 experiments' controller: the defaults, with slip seen and answered (issue 16), the
#: force set-points slewing at 10 N/s (twice the default) while a contact slips
FIG5_CONTROL = ControlParams(slip=SlipParams(enabled=True, force_rate=10.0))
#: :data:`FIG5_CONTROL` with the raised grip allowed up to 5 N, past the planner's ``f_max``
#: 3 N (the fingers' actuators give ~18 N along the normals of the Fig. 5 grasp): issue 25's
#: option for the 200 g sphere (3 -> 12 and 5 -> 17 of 20 on seeds 1000-1019 / 9100-9119); not
#: the default: the cylinder across the fingers loses 2 runs of 20 on each set and a mu 0.4
#: hold goes sooner (docs/robustness.md, issue 25)
FIG5_CONTROL_GRIP_5N = ControlParams(slip=SlipParams(enabled=True, force_rate=10.0, f_limit=5.0))
#: :data:`FIG5_CONTROL_GRIP_5N` with the planner compensating a 100 g object (``mass_estimate``
#: 0.1 kg, the default's 10 g): issue 25's second round, for the 200 g sphere and the cylinders
#: (docs/robustness.md, issue 25, second round)
FIG5_CONTROL_GRIP_5N_100G = replace(FIG5_CONTROL_GRIP_5N, mass_estimate=0.1)
#: :data:`FIG5_CONTROL_GRIP_5N` with slip thresholds that follow the measured noise of the
#: readings (issue 25's option; at 3x the paper's noise it loses runs the fixed thresholds keep)
FIG5_CONTROL_NOISE_FOLLOWING = ControlParams(
    slip=SlipParams(enabled=True, force_rate=10.0, f_limit=5.0, noise_speed=1.5, noise_common=1.0)
)
#: :data:`FIG5_CONTROL` for low friction (issue 25's option, not the default): the passive
#: forces planned inside friction cones about the measured normals (``SlipParams.cone_mu`` 0.3,
#: lowered online to 0.7 of the ratio a contact held with when it starts to slip, to 0.15 at
#: least; every normal force at least 1 N times the grip), and eq. (1)'s position gain 8 /s
#: without damping (the default 32 /s pushes the contacts' friction to its limit). mu 0.5 0 ->
#: 6 of 20 (seeds 0-19), mu 0.3 still 0; the held conditions lose turns (docs/robustness.md,
#: issue 25, the cone plan)
FIG5_CONTROL_CONE = ControlParams(
    kp_position=8.0,
    kd_position=0.0,
    slip=SlipParams(
        enabled=True, force_rate=10.0, cone_mu=0.3, cone_mu_from_slip=0.7, cone_mu_min=0.15
    ),
)
#: approach gap: the fingers start this far off the object and close onto it [m]
PREGRASP_GAP = 0.003
OBJECTS = ("sphere", "ellipsoid", "cylinder", "superquadric")
#: the help of the commands' ``--coupled`` (:attr:`Setup.coupled`)
COUPLED_HELP = (
    "the Shadow Hand as it is built: J1 follows J2 in F, M, R, L (18 actuated finger joints) "
    "in the controller and the plant (default: 22 independent joints, as in the paper)"
)
#: the commands' ``--plant``: name -> :data:`handctl.sim.BACKENDS` backend
PLANTS = {"mujoco": "mujoco", "published": "mujoco-published", "drake": "drake"}
PLANT_HELP = (
    "the plant: 'mujoco', our URDF in MuJoCo; 'published', the Shadow Hand MJCF of "
    "gymnasium-robotics as it ships (needs --coupled and the extra handctl[published]); "
    "'drake', our URDF in Drake (needs the extra handctl[drake])"
)


@dataclass(frozen=True)
class Setup:
    """Object and sensing of one experiment (the plant's side; the controller never sees it).

    shape: ``"sphere"``, ``"ellipsoid"``, ``"cylinder"`` or ``"superquadric"``.
    diameter: sphere diameter, the ellipsoid's two short axes, the cylinder's diameter, the
        superquadric's edge [m].
    length: the ellipsoid's long axis / the cylinder's length [m] (ignored for a sphere).
    mass: [kg]. friction: sliding friction coefficient [-].
    mount: ``"palm-down"`` (gravity pulls the object away from the palm) or ``"fingers-down"``
        (the hand hangs, fingers pointing down: the object rests in the fingertips' cup with the
        thumb on top, so the thumb can let go).
    noise: ``"paper"``, ``"none"``, or a factor on the paper's noise (the hand's
        ``SimHandSpec.noise``: the paper's figures on both shipped hands).
    faults: keyword arguments of ``handctl.sim.sensing.SensingFaults``.
    control: controller parameters (:data:`FIG5_CONTROL`: the defaults with the slip answer).
    grasp_radius: the radius the initial grasp is synthesised for [m]; None: the rough size a
        camera gives, the object's bounding sphere (:func:`grasp_radius`).
    long_axis: the hand axis (``"x"`` lateral, ``"y"`` palm normal, ``"z"`` the fingers'
        direction) a non-spherical object's long axis lies along.
    closing: when the closing grasp is accepted (:mod:`handctl.planning.closing`; Fig. 5
    experiments);
        None: the object is released at the end of the scheduled grasp phase.
    rough_size: the grasp is synthesised on the object's bounding sphere (what a camera
        gives); False: on the sphere of its smallest radius (``diameter / 2``, the grasp points
        known, as before issue 16; the demo's gait keeps it).
    object_rotation: a rotation vector [rad] in the hand's base frame applied to the object's
        start orientation (after ``long_axis``): e.g. a cube turned to put an edge towards the
        palm.
    exponent: a superquadric's exponent [-] (``shape="superquadric"``: a rounded cube of edge
        ``diameter``; 2 is a sphere, larger is squarer).
    hand: a shipped hand (``handctl.sim.scene.SIM_HANDS``); :func:`hand_setup` gives its
        defaults (object size, grasp margin).
    grasp_margin, grasp_starts: the initial grasp's ``limit_margin`` and ``starts``
        (:class:`handctl.model.synthesis.GraspSynthesisParams`).
    grasp_support: the initial grasp keeps the object's centre this far [m] inside the
        triangle of the index, middle and ring fingers' contacts seen along gravity
        (``GraspSynthesisParams.support``, ``support_margin``), so that those three can carry
        it while the thumb explores (the finger gait); None: not constrained.
    coupled: the Shadow Hand as it is built (J1 follows J2 in F, M, R, L: 18 actuated finger
        joints, :func:`handctl.model.hand.shadow_couplings`), in the controller and the plant; False
        (default): 22 independent joints, as the paper's simulation has them.
    grasp_optimum: start from the K-th local optimum of the grasp search
        (:func:`handctl.model.synthesis.grasp_optima`; 0 is the chosen one) instead of the chosen
        grasp; None: the chosen grasp (shipped for the experiments' searches).
    plant: the plant, a name of :data:`PLANTS` (``"published"``: the published Shadow Hand
        MJCF, :mod:`handctl.sim.published`; the controller keeps our URDF; ``"drake"``: our
        URDF in Drake, :mod:`handctl.sim.drake_plant`).
    grasp_perturbation: move the initial grasp's joints by Gaussian noise of this size [rad],
        seeded by the run's seed, and project it back onto the pads-on-the-sphere constraints
        (:func:`handctl.model.synthesis.perturbed_grasp`); 0: none.
    """

    shape: str = "sphere"
    diameter: float = 0.05
    length: float = 0.06
    mass: float = 0.05
    friction: float = 1.0
    noise: str | float = "paper"
    faults: dict = field(default_factory=dict)
    control: ControlParams = FIG5_CONTROL
    link_scale_error: float = 0.0
    mount: str = "palm-down"
    grasp_margin: float = 0.05
    hand: str = "shadow"
    grasp_starts: int = GraspSynthesisParams.starts
    grasp_support: float | None = None
    grasp_radius: float | None = None
    long_axis: str = "x"
    closing: ClosingParams | None = field(default_factory=ClosingParams)
    rough_size: bool = True
    exponent: float = 4.0
    object_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    coupled: bool = False
    grasp_optimum: int | None = None
    grasp_perturbation: float = 0.0
    plant: str = "mujoco"


HANDS = ("shadow", "allegro")
#: the paper's grasp: thumb, index, middle and ring finger (by role, whatever a hand calls them)
GRASP_ROLES = ("thumb", "index", "middle", "ring")


def grasp_fingers(hand: HandModel) -> tuple[str, ...]:
    """The names of the hand's thumb, index, middle and ring fingers."""
    return fingers_by_role(hand.description, GRASP_ROLES)


def fig5_params(hand: HandModel, **changes) -> Fig5Params:
    """Fig. 5's schedule on ``hand``: its ring finger relaxes, its four grasp fingers hold."""
    (ring,) = fingers_by_role(hand.description, ("ring",))
    changes.setdefault("relax_finger", ring)
    changes.setdefault("grasp_fingers", grasp_fingers(hand))
    return Fig5Params(**changes)


def hand_setup(hand: str = "shadow", **changes) -> Setup:
    """The Setup of a shipped hand: its ``SimHandSpec``'s object diameter and grasp margin
    unless ``changes`` say otherwise (``hand_setup("shadow") == Setup()``)."""
    from handctl.sim.scene import sim_hand_spec

    spec = sim_hand_spec(hand)
    changes.setdefault("diameter", spec.object_diameter)
    changes.setdefault("grasp_margin", spec.grasp_margin)
    return Setup(hand=hand, **changes)


def add_object_options(parser) -> None:
    """The object options ``--object``, ``--diameter`` and ``--length`` (``handctl demo`` and
    ``handctl experiment fig5``); ``--diameter`` defaults to None: the hand's sphere."""
    from handctl.cli.args import number

    parser.add_argument(
        "--object", default="sphere", choices=OBJECTS, help="the object (unknown to the controller)"
    )
    parser.add_argument(
        "--diameter",
        type=number(0.03, 0.08, "m"),
        default=None,
        help="sphere diameter, ellipsoid's short axes, cylinder's diameter, cube's edge [m] "
        "(default: the hand's, 0.05 Shadow, 0.06 Allegro)",
    )
    parser.add_argument(
        "--length",
        type=number(0.03, 0.12, "m"),
        default=0.06,
        help="ellipsoid's long axis / cylinder's length [m]",
    )


def add_plant_option(parser) -> None:
    """``--plant`` (``handctl demo`` and ``handctl experiment fig5``)."""
    parser.add_argument("--plant", default="mujoco", choices=tuple(PLANTS), help=PLANT_HELP)


def object_spec(setup: Setup):
    from handctl.sim.objects import ObjectSpec

    r = setup.diameter / 2
    if setup.shape == "sphere":
        size = (r,)
    elif setup.shape == "ellipsoid":
        size = (r, r, setup.length / 2)
    elif setup.shape == "cylinder":
        size = (r, setup.length / 2)
    elif setup.shape == "superquadric":
        size = (r, r, r, setup.exponent)
    else:
        raise ExperimentError(f"unknown object {setup.shape!r}; valid: {', '.join(OBJECTS)}")
    return ObjectSpec(shape=setup.shape, size=size, mass=setup.mass, friction=setup.friction)


def sensor_noise(noise: str | float, hand: str = "shadow"):
    """The plant's sensor noise: ``"paper"`` is the hand's (``SimHandSpec.noise``), a factor
    scales it, ``"none"`` turns it off."""
    import dataclasses

    from handctl.sim.scene import sim_hand_spec
    from handctl.sim.sensing import SensorNoise

    base = sim_hand_spec(hand).noise
    if noise == "paper":
        return base
    if noise == "none":
        return SensorNoise.off()
    try:
        scale = float(noise)
    except (TypeError, ValueError):
        raise ExperimentError(f"noise must be 'paper', 'none' or a factor, got {noise!r}") from None
    return dataclasses.replace(base, scale=scale)


#: the smallest sphere the initial grasp is synthesised on [m]: below it the synthesis packs F,
#: M and R side by side across a small sphere (their pads cross, and the 4 cm sphere's own grasp
#: lost a true contact after the ring finger let go in 17/20 runs); a smaller object is closed
#: onto from this sphere's grasp
MIN_GRASP_RADIUS = 0.0225
#: the rough size is rounded up to this grid [m] (a camera's bounding sphere is coarse; and one
#: synthesis, cached, serves every object of a size class)
GRASP_RADIUS_STEP = 0.0025


def grasp_radius(setup: Setup) -> float:
    """The radius [m] the initial grasp is synthesised for: ``setup.grasp_radius``, or the
    object's bounding sphere (the rough size a camera gives) rounded up to
    :data:`GRASP_RADIUS_STEP`, at least :data:`MIN_GRASP_RADIUS`."""
    if setup.grasp_radius is not None:
        return float(setup.grasp_radius)
    if not setup.rough_size:
        return setup.diameter / 2
    rough = object_spec(setup).bounding_radius
    rough = GRASP_RADIUS_STEP * np.ceil(rough / GRASP_RADIUS_STEP - 1e-9)
    return float(max(MIN_GRASP_RADIUS, rough))


def initial_grasp(hand: HandModel, setup: Setup, seed: int = 0) -> SphereGrasp:
    """The grasp the experiment starts from: synthesised on a sphere of :func:`grasp_radius`
    (``setup.grasp_optimum`` and ``setup.grasp_perturbation`` choose another; ``seed`` seeds
    the perturbation).

    The sphere is placed where the object's centre will be; a non-spherical object is oriented
    with its long axis along ``setup.long_axis``, and the fingers close onto it from their
    pre-grasp gap along the synthesised directions (:mod:`handctl.planning.closing`).
    """
    radius, fingers, params = grasp_search(hand, setup)
    if setup.grasp_optimum is None:
        grasp = synthesize_sphere_grasp(hand, radius, fingers, params=params)
    else:
        optima = grasp_optima(hand, radius, fingers, params=params)
        if not 0 <= setup.grasp_optimum < len(optima):
            raise ExperimentError(
                f"grasp_optimum must be in 0..{len(optima) - 1} (the search found "
                f"{len(optima)} local optima), got {setup.grasp_optimum!r}"
            )
        grasp = optima[setup.grasp_optimum]
    if setup.grasp_perturbation:
        grasp = perturbed_grasp(hand, grasp, setup.grasp_perturbation, seed, params)
    return grasp


def grasp_search(
    hand: HandModel, setup: Setup
) -> tuple[float, tuple[str, ...], GraspSynthesisParams]:
    """(radius [m], fingers, params) of the initial grasp's search on ``hand`` for ``setup``."""
    fingers = grasp_fingers(hand)
    support = {}
    if setup.grasp_support is not None:
        thumb = fingers_by_role(hand.description, ("thumb",))[0]
        support = dict(
            support=tuple(f for f in fingers if f != thumb), support_margin=setup.grasp_support
        )
    params = GraspSynthesisParams(
        limit_margin=setup.grasp_margin, starts=setup.grasp_starts, **support
    )
    return grasp_radius(setup), fingers, params


def setup_hand(setup: Setup) -> HandModel:
    """The mounted hand of ``setup`` (its hand, mount and coupled mode)."""
    import inspect

    from handctl.model.hand import HANDS as BUILDERS
    from handctl.sim.scene import mounted_hand

    kwargs = {"coupled": True} if setup.coupled else {}
    if setup.coupled and "coupled" not in inspect.signature(BUILDERS[setup.hand]).parameters:
        raise ExperimentError(f"the {setup.hand} hand has no coupled mode")
    return mounted_hand(setup.hand, T_world_base=hand_mount(setup.mount, setup.hand), **kwargs)


def grasp_record(grasp: SphereGrasp, setup: Setup) -> dict:
    """Where a run's initial grasp came from, for its ``summary.json``."""
    return {
        "source": grasp.source,
        "search": grasp.key,
        "optimum": setup.grasp_optimum,
        "perturbation_rad": setup.grasp_perturbation,
        "radius_m": grasp.radius,
        "limit_margin": grasp.limit_margin,
        "centroid_offset_m": grasp.centroid_offset,
        "q": grasp.q,
    }


def object_pose(hand: HandModel, grasp: SphereGrasp, setup: Setup) -> np.ndarray:
    T = grasp.T_world_object()
    if setup.shape not in ("sphere", "superquadric"):
        # long axis (object z) along the hand axis long_axis (x: across the fingers)
        # the hand frame's axis (handctl.model.hand.R_base_hand: x across the fingers on every hand)
        R_world_hand = hand.T_world_base.rotation @ R_base_hand(hand.description)
        axis_base = R_world_hand[:, "xyz".index(setup.long_axis)]
        z = axis_base / np.linalg.norm(axis_base)
        a = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(a, z)
        x /= np.linalg.norm(x)
        T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    if any(setup.object_rotation):
        import pinocchio as pin

        R_base = hand.T_world_base.rotation @ R_base_hand(hand.description)  # the hand frame
        turn = R_base @ pin.exp3(np.asarray(setup.object_rotation, dtype=float)) @ R_base.T
        T[:3, :3] = turn @ T[:3, :3]
    return T


def build(setup: Setup, seed: int, control_dt: float = 0.005):
    """(hand, grasp, plant, controller) for an experiment, reset and ready to run."""
    from handctl.sim import make_plant
    from handctl.sim.sensing import SensingFaults

    if setup.plant not in PLANTS:
        raise ExperimentError(f"unknown plant {setup.plant!r}; valid: {', '.join(PLANTS)}")
    if setup.plant == "published":
        from handctl.sim.published import assets_dir

        assets_dir()  # before the grasp synthesis: without the extra, an error at once
        if not setup.coupled:
            raise ExperimentError("--plant published needs --coupled (its J1 follows J2)")
    if setup.plant == "drake":
        from handctl.sim.drake_plant import require_pydrake

        require_pydrake()  # before the grasp synthesis: without the extra, an error at once
    hand = setup_hand(setup)
    grasp = initial_grasp(hand, setup, seed)
    T_object = object_pose(hand, grasp, setup)
    plant_hand = hand
    if setup.link_scale_error:
        plant_hand = _mismatched_hand(hand, setup.link_scale_error)
    plant = make_plant(
        PLANTS[setup.plant],
        plant_hand,
        object_spec(setup),
        noise=sensor_noise(setup.noise, setup.hand),
        faults=SensingFaults(**setup.faults),
        control_dt=control_dt,
        T_world_object=T_object,
    )
    q_pre = retract(hand, grasp.q, grasp.fingers, grasp.n_world_contact, PREGRASP_GAP)
    plant.reset(q_pre, T_object, seed=seed)
    ctrl = LocalManipulationController(hand, plant.control_dt, setup.control, q_rest=grasp.q)
    ctrl.reset(q_pre)
    for finger, n in zip(grasp.fingers, grasp.n_world_contact, strict=True):
        ctrl.set_approach(finger, n)
    return hand, grasp, plant, ctrl


MOUNTS = ("palm-down", "fingers-down", "palm-up")


def hand_mount(name: str, hand: str = "shadow") -> np.ndarray:
    """``T_world_base`` (4, 4) of a named mount (see :class:`Setup`) of a shipped hand."""
    from handctl.sim.scene import default_mount

    T = default_mount(hand)
    if name == "palm-down":
        return T
    turns = {
        "fingers-down": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),  # y +90°
        "palm-up": np.diag([1.0, -1.0, -1.0]),  # 180° about x, the fingers' direction
    }
    if name in turns:
        R = turns[name]
        out = np.eye(4)
        out[:3, :3] = R @ T[:3, :3]
        out[:3, 3] = R @ T[:3, 3]
        return out
    raise ExperimentError(f"unknown mount {name!r}; valid: {', '.join(MOUNTS)}")


def _mismatched_hand(hand: HandModel, scale_error: float) -> HandModel:
    """A HandModel of a URDF whose finger link offsets are off by ``scale_error`` (fraction)."""
    import hashlib
    import os
    import re
    from pathlib import Path

    from handctl.model.hand import HandDescription
    from handctl.resources import cache_dir

    text = Path(hand.description.urdf_path).read_text()

    def scale(match):
        xyz = [float(v) * (1.0 + scale_error) for v in match.group(2).split()]
        return f'{match.group(1)}"{" ".join(f"{v:.9g}" for v in xyz)}"'

    # scale the phalanx lengths: the origins of the joints inside each finger, and of the tips
    # (not the knuckles' placement on the palm)
    pattern = re.compile(
        r'(<joint name="rh_(?:(?:FF|MF|RF|LF)J[12]|THJ[1-3]|(?:ff|mf|rf|lf|th)tip_joint)"'
        r'.*?<origin xyz=)"([^"]*)"',
        re.DOTALL,
    )
    scaled, count = pattern.subn(scale, text)
    if count != 16:
        raise ExperimentError(f"model mismatch: expected 16 finger joint origins, found {count}")
    # in the user cache folder, one file per content (not a new temporary folder per trial)
    digest = hashlib.sha256(scaled.encode()).hexdigest()[:20]
    path = cache_dir("mismatched-urdf", digest, "shadow_hand.urdf")
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(scaled)
        tmp.replace(path)
    d = hand.description
    desc = HandDescription(d.name, path, d.fingers, d.locked_joints, d.couplings)
    return HandModel(desc, hand.T_world_base.homogeneous)
