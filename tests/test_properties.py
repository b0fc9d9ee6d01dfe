"""Property-based tests (hypothesis) of the public API against bad input (issue 8).

The one property, everywhere public: a call either works (and then returns finite numbers where
numbers are due) or raises a :class:`handctl.errors.HandctlError` subclass with a message that
names the bad argument. Never a raw ValueError / IndexError / TypeError / LinAlgError from numpy,
Pinocchio, OSQP or MuJoCo; no NaN ever reaches a :class:`~handctl.plant.Command`; MuJoCo never
receives a non-finite target.

Strategies feed NaN, inf, huge and negative numbers, wrong shapes and dtypes, strings and None,
empty contact sets and degenerate grasps (coincident, collinear, two-finger, one-finger).
Expensive objects (hands, plants, a grasped observation) are built once per module.

Known bugs in modules this file does not own are ``xfail(strict=True)`` with the bug as reason.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from handctl.controller.control import ControlParams, LocalManipulationController
from handctl.controller.estimation import EstimatorParams
from handctl.controller.slip import SlipParams
from handctl.errors import (
    ControlError,
    ForcePlanError,
    GraspError,
    HandctlError,
    HandModelError,
    ParameterError,
    PlantError,
)
from handctl.forces import (
    STATUSES,
    CentroidForcePlanner,
    CentroidParams,
    FrictionConeParams,
    FrictionConePlanner,
    OSQPSettings,
)
from handctl.model import grasp as gr
from handctl.model.hand import FingerSpec, HandModel, shadow_description
from handctl.model.synthesis import GraspSynthesisParams, synthesize_sphere_grasp
from handctl.planning.exploration import ExplorationParams, StabilityObjective, SurfaceExplorer
from handctl.planning.gait import GaitParams
from handctl.plant import Command, Observation, check_command
from handctl.sim import (
    Dropout,
    GeometricPlant,
    MujocoPlant,
    ObjectSpec,
    SensingFaults,
    SensorNoise,
    find_grasp,
    mounted_hand,
)

#: HANDCTL_PROPERTY_SCALE=10 runs ten times the examples (a deeper search than the default)
_SCALE = float(os.environ.get("HANDCTL_PROPERTY_SCALE", "1"))
FAST = settings(
    max_examples=int(100 * _SCALE),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
SLOW = settings(
    max_examples=int(40 * _SCALE),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

NAN, INF = float("nan"), float("inf")


# --------------------------------------------------------------------------------------------
# the property, as helpers


def call(fn, *args, name: str | tuple[str, ...] | None = None, errors=HandctlError, **kwargs):
    """``fn(*args, **kwargs)``; its result, or None if it raised one of ``errors`` properly.

    Any other exception fails the test. A raised error must carry a message, and name the
    argument ``name`` (any of them, if a tuple) when given.
    """
    try:
        return fn(*args, **kwargs)
    except errors as exc:
        text = str(exc)
        assert text.strip(), f"{type(exc).__name__} without a message"
        if name is not None:
            names = (name,) if isinstance(name, str) else name
            assert any(n in text for n in names), f"message does not name {names}: {text!r}"
        return None


def assert_raises(fn, *args, errors=HandctlError, name=None, **kwargs):
    """``fn`` must raise one of ``errors`` (with a message naming ``name``)."""
    sentinel = object()
    try:
        result = fn(*args, **kwargs)
    except errors as exc:
        text = str(exc)
        assert text.strip(), f"{type(exc).__name__} without a message"
        if name is not None:
            names = (name,) if isinstance(name, str) else name
            assert any(n in text for n in names), f"message does not name {names}: {text!r}"
        return exc
    else:
        result = sentinel if result is None else result
        pytest.fail(f"{fn.__qualname__} accepted bad input and returned {result!r}")


def finite(x) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


# --------------------------------------------------------------------------------------------
# strategies

#: every float, NaN and the infinities included
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
#: floats of a sane size (a hand, an object, forces: far below overflow)
sane_float = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, width=64)
bad_float = st.sampled_from([NAN, INF, -INF])
#: a value that is not a number at all
not_a_number = st.one_of(
    st.none(),
    st.text(max_size=3),
    st.just([1.0, "x"]),
    st.just({"a": 1}),
    st.just(object()),
)
#: anything a careless caller might pass where a positive number is due
bad_scalar = st.one_of(
    bad_float,
    st.floats(max_value=-1e-12, allow_nan=False, allow_infinity=False),
    st.just(0.0),
    not_a_number,
)

#: any value a parameter field may be given: bad scalars, large and small numbers, flags, text,
#: tuples, lists and dicts (the parameters' property tests draw from it)
any_field_value = st.one_of(
    bad_scalar,
    st.floats(1e3, 1e300),
    st.floats(0.0, 2.0),
    st.booleans(),
    st.integers(-3, 3),
    st.text(max_size=3),
    st.tuples(st.text(max_size=2)),
    st.lists(st.floats(allow_nan=True), max_size=2),
    st.dictionaries(st.text(max_size=1), st.integers(), max_size=1),
)


def shapes(max_dims: int = 3, max_side: int = 6):
    return hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side)


def arrays_any(shape=None, elements=any_float):
    """Float arrays of any (or the given) shape and any values."""
    return hnp.arrays(np.float64, shapes() if shape is None else shape, elements=elements)


@st.composite
def poisoned(draw, base: np.ndarray):
    """``base`` with one entry replaced by NaN, inf or -inf."""
    arr = np.array(base, dtype=float, copy=True)
    if arr.size == 0:
        return arr
    flat = arr.reshape(-1)
    flat[draw(st.integers(0, flat.size - 1))] = draw(bad_float)
    return arr


def wrong_shape(good: tuple[int, ...]):
    """Float arrays of any shape but ``good``."""
    return arrays_any(elements=sane_float).filter(lambda a: a.shape != good)


@st.composite
def unit_vectors(draw, n: int):
    v = draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(-1, 1, width=64)))
    norm = np.linalg.norm(v, axis=1)
    v[norm < 1e-3] = (0.0, 0.0, 1.0)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def points(n_min: int = 0, n_max: int = 6, elements=sane_float):
    return st.integers(n_min, n_max).flatmap(
        lambda n: hnp.arrays(np.float64, (n, 3), elements=elements)
    )


@st.composite
def degenerate_grasps(draw):
    """(kind, p (nc, 3), n (nc, 3)): coincident, collinear, two contacts, one contact."""
    kind = draw(st.sampled_from(["coincident", "collinear", "two", "one"]))
    origin = draw(hnp.arrays(np.float64, 3, elements=st.floats(-0.1, 0.1, width=64)))
    axis = draw(unit_vectors(1))[0]
    if kind == "coincident":
        nc = draw(st.integers(2, 5))
        p = np.tile(origin, (nc, 1))
    elif kind == "collinear":
        nc = draw(st.integers(3, 5))
        s = draw(hnp.arrays(np.float64, nc, elements=st.floats(-0.05, 0.05, width=64), unique=True))
        assume(np.ptp(s) > 1e-3)
        p = origin + s[:, None] * axis
    elif kind == "two":
        nc = 2
        p = np.stack((origin - 0.02 * axis, origin + 0.02 * axis))
    else:
        nc = 1
        p = origin[None]
    n = draw(unit_vectors(nc))
    return kind, p, n


finger_names = st.one_of(
    st.sampled_from(["th", "ff", "mf", "rf", "lf"]),
    st.text(max_size=4),
    st.none(),
    st.integers(-3, 7),
    st.just(["th"]),
)


# --------------------------------------------------------------------------------------------
# hand.py: HandModel and HandConfiguration


@pytest.fixture(scope="module")
def shadow_cfg(shadow):
    return shadow.configuration()


q_like = st.one_of(
    arrays_any(),
    arrays_any((22,)),
    st.builds(lambda a: a, arrays_any((22,), elements=st.floats(-1e150, 1e150, width=64))),
    not_a_number,
    st.lists(st.text(max_size=2), min_size=22, max_size=22),
)


@FAST
@given(q=q_like)
def test_check_q_clamp_and_update_work_or_raise_hand_model_error(shadow, shadow_cfg, q):
    out = call(shadow.check_q, q, name="q", errors=HandModelError)
    if out is not None:
        assert out.shape == (shadow.nq,) and finite(out)
    clamped = call(shadow.clamp, q, errors=HandModelError)
    if clamped is not None:
        assert finite(clamped)
        assert np.all(clamped >= shadow.lower) and np.all(clamped <= shadow.upper)
    call(shadow.within_limits, q, errors=HandModelError)
    q_before = shadow_cfg.q.copy()
    if call(shadow_cfg.update, q, name="q", errors=HandModelError) is None and out is None:
        np.testing.assert_array_equal(shadow_cfg.q, q_before)  # a rejected q changes nothing


@FAST
@given(q=hnp.arrays(np.float64, (22,), elements=st.floats(-1e6, 1e6, width=64)))
def test_any_finite_q_gives_finite_kinematics(shadow, q):
    cfg = shadow.configuration(q)
    assert finite(cfg.tip_positions()) and finite(cfg.tip_transforms())
    J, m = cfg.contact_kinematics()
    assert finite(J) and finite(m) and np.all(m >= 0)
    for f in shadow.finger_names:
        assert finite(cfg.point_jacobian(f))
        assert math.isfinite(cfg.manipulability(f))


@FAST
@given(finger=finger_names, p=st.one_of(st.none(), arrays_any(), not_a_number))
def test_finger_queries_work_or_raise_hand_model_error(shadow, shadow_cfg, finger, p):
    for fn in (
        shadow.finger_index,
        shadow.finger,
        shadow.finger_joint_indices,
        shadow.finger_joint_names,
        shadow_cfg.tip_position,
        shadow_cfg.tip_pose,
    ):
        call(fn, finger, errors=HandModelError)
    call(shadow.finger_indices, [finger, "th"], errors=HandModelError)
    call(shadow.joint_index, finger, errors=HandModelError)
    call(shadow_cfg.frame_pose, finger, errors=HandModelError)
    for fn in (shadow_cfg.point_jacobian, shadow_cfg.finger_jacobian, shadow_cfg.manipulability):
        out = call(fn, finger, p, errors=HandModelError)
        if out is not None and (p is None or np.max(np.abs(np.asarray(p, float))) < 1e100):
            assert finite(out)


@pytest.mark.parametrize("finger", ["th", "lf"])
def test_point_jacobian_names_the_bad_point(shadow_cfg, finger):
    for p in ([NAN, 0, 0], [0, INF, 0], np.zeros(4), np.zeros((1, 3)), "abc"):
        assert_raises(shadow_cfg.point_jacobian, finger, p, errors=HandModelError, name="p_world")


@FAST
@given(T=st.one_of(arrays_any(), arrays_any((4, 4)), not_a_number))
def test_mount_pose_works_or_raises_hand_model_error(T):
    hand = call(HandModel, shadow_description(), T, name="T_world_base", errors=HandModelError)
    if hand is not None:
        assert finite(hand.T_world_base.homogeneous)


@SLOW
@given(
    radius=st.one_of(bad_scalar, st.floats(1e-4, 0.05)),
    pad=st.one_of(
        arrays_any((3,)), st.just((0.0, 0.0, 0.0)), st.just((0.0, -1.0, 0.0)), not_a_number
    ),
    tip=st.sampled_from(["rh_thtip", "no_such_frame", ""]),
    name=st.sampled_from(["th", "ff"]),
)
def test_finger_specs_are_validated(radius, pad, tip, name):
    base = shadow_description()
    fingers = (FingerSpec(name, tip, radius, pad), *base.fingers[1:])
    desc = dataclasses.replace(base, fingers=fingers)
    hand = call(HandModel, desc, errors=HandModelError)
    if hand is not None:
        assert np.all(hand.tip_radii > 0) and finite(hand.tip_radii)
        normals = np.array([f.pad_normal for f in hand.fingers], dtype=float)
        assert finite(normals)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)


def test_bad_descriptions_raise_hand_model_error(tmp_path):
    base = shadow_description()
    bad = [
        dataclasses.replace(base, urdf_path=tmp_path / "missing.urdf"),
        dataclasses.replace(base, locked_joints={"no_such_joint": 0.0}),
        dataclasses.replace(base, fingers=(base.fingers[0], base.fingers[0])),
    ]
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name=")
    bad.append(dataclasses.replace(base, urdf_path=tmp_path / "broken.urdf"))
    for desc in bad:
        assert_raises(HandModel, desc, errors=HandModelError)


# --------------------------------------------------------------------------------------------
# grasp.py: grasp matrix and quality measures

contact_models = st.one_of(st.sampled_from(gr.CONTACT_MODELS), st.text(max_size=3), st.none())
torque_scales = st.one_of(st.none(), st.floats(1e-3, 1.0), bad_scalar)
mus = st.one_of(st.floats(0.05, 2.0), bad_scalar, st.floats(1e3, 1e300))
n_faces_any = st.one_of(st.integers(-2, 12), st.floats(3, 8), st.booleans(), not_a_number)
#: contact positions of a sane and of an absurd (but finite) size
huge_float = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False, width=64)


@FAST
@given(
    p=st.one_of(points(), points(elements=huge_float), arrays_any(), not_a_number),
    p_ref=st.one_of(arrays_any((3,)), arrays_any(), not_a_number),
    model=contact_models,
    n=st.one_of(st.none(), arrays_any(), st.integers(0, 4).flatmap(unit_vectors)),
)
def test_grasp_matrix_works_or_raises_grasp_error(p, p_ref, model, n):
    G = call(gr.grasp_matrix, p, p_ref, model, n, errors=GraspError)
    if G is not None:
        assert G.shape[0] == 6 and finite(G)


G_like = st.one_of(
    arrays_any(),
    hnp.arrays(np.float64, st.tuples(st.just(6), st.integers(0, 18)), elements=any_float),
    hnp.arrays(np.float64, st.tuples(st.just(6), st.integers(1, 18)), elements=huge_float),
    not_a_number,
)


@FAST
@given(G=G_like, torque_scale=torque_scales)
def test_measures_of_G_are_finite_or_raise_grasp_error(G, torque_scale):
    for fn in (gr.stability, gr.sigma_min, gr.isotropy):
        value = call(fn, G, torque_scale, name=("G", "torque_scale"), errors=GraspError)
        if value is not None:
            assert math.isfinite(value) and value >= 0.0, (fn.__name__, value)
    s = call(gr.singular_values, G, torque_scale, errors=GraspError)
    if s is not None:
        assert s.shape == (6,) and finite(s)
    iso = call(gr.isotropy, G, torque_scale, errors=GraspError)
    if iso is not None:
        assert 0.0 <= iso <= 1.0 + 1e-12


@FAST
@given(
    p=st.one_of(points(1, 5), points(1, 5, elements=huge_float), arrays_any(), not_a_number),
    n=st.one_of(st.integers(0, 5).flatmap(unit_vectors), arrays_any(), not_a_number),
    mu=mus,
    n_faces=n_faces_any,
    torque_scale=torque_scales,
)
def test_cone_measures_work_or_raise_grasp_error(p, n, mu, n_faces, torque_scale):
    frames = call(gr.contact_frames, n, errors=GraspError)
    if frames is not None:
        assert finite(frames)
    edges = call(gr.friction_pyramid, n, mu, n_faces, errors=GraspError)
    if edges is not None:
        assert finite(edges)
    W = call(gr.primitive_wrenches, p, n, mu, n_faces, None, torque_scale, errors=GraspError)
    if W is not None:
        assert finite(W)
    eps = call(gr.ferrari_canny_l1, p, n, mu, n_faces, torque_scale, errors=GraspError)
    if eps is not None:
        assert math.isfinite(eps) and eps >= 0.0
    closure = call(gr.is_force_closure, p, n, mu, n_faces, errors=GraspError)
    assert closure is None or isinstance(closure, bool)


@FAST
@given(grasp=degenerate_grasps(), mu=st.floats(0.1, 1.5))
def test_degenerate_grasps_have_zero_quality_not_errors(grasp, mu):
    kind, p, n = grasp
    G = gr.grasp_matrix(p, p.mean(axis=0))
    scale = np.abs(G).max()
    assert gr.stability(G) <= 1e-9 * max(scale, 1.0) ** 6
    assert gr.sigma_min(G) <= 1e-9 * max(scale, 1.0)
    assert 0.0 <= gr.isotropy(G) <= 1e-6
    # no torque about the line of the contacts (or about any axis, for coincident contacts)
    assert gr.ferrari_canny_l1(p, n, mu) == 0.0
    assert gr.is_force_closure(p, n, mu) is False
    Gn = gr.grasp_matrix(p, p.mean(axis=0), "frictionless", n)
    assert finite(Gn) and gr.stability(Gn) <= 1e-9


def test_empty_contact_sets_raise_grasp_error():
    empty = np.zeros((0, 3))
    assert_raises(gr.grasp_matrix, empty, np.zeros(3), errors=GraspError, name="p_world_contact")
    assert_raises(gr.contact_frames, empty, errors=GraspError, name="n_world_contact")
    assert_raises(gr.ferrari_canny_l1, empty, empty, 0.5, errors=GraspError)
    assert_raises(gr.is_force_closure, empty, empty, 0.5, errors=GraspError)
    assert_raises(gr.stability, np.zeros((6, 0)), errors=GraspError, name="G")


# --------------------------------------------------------------------------------------------
# forces.py: planners and their parameters

# proxqp-direct where proxsuite is installed (the handctl[bench] and [test] extras)
_PROXQP = ["proxqp-direct"] if importlib.util.find_spec("proxsuite") else []
CENTROID_SOLVERS = ["osqp-persistent", "closed-form", "daqp-direct", "quadprog", *_PROXQP]
CONE_SOLVERS = ["active-set", "osqp-persistent", "daqp-direct", "quadprog", *_PROXQP]


@pytest.fixture(scope="module")
def centroid_planners():
    return {s: CentroidForcePlanner(solver=s) for s in CENTROID_SOLVERS}


@pytest.fixture(scope="module")
def cone_planners():
    return {s: FrictionConePlanner(solver=s) for s in CONE_SOLVERS}


masks = st.one_of(
    st.none(),
    st.integers(0, 6).flatmap(lambda n: hnp.arrays(np.bool_, n)),
    arrays_any(),
    st.just([True, False]),
)
forces_like = st.one_of(
    hnp.arrays(np.float64, 3, elements=sane_float),
    hnp.arrays(np.float64, 3, elements=huge_float),
    arrays_any(),
    not_a_number,
)


def check_plan(plan, nc: int, f_bounds: tuple[float, float] | None):
    assert plan.status in STATUSES
    assert plan.magnitudes.shape == (nc,) and finite(plan.magnitudes)
    assert finite(plan.forces) and plan.forces.shape == (nc, 3)
    assert finite(plan.directions)
    assert math.isfinite(plan.equilibrium_residual) and math.isfinite(plan.torque_residual)
    if f_bounds is not None and plan.status not in ("too-few-contacts", "degenerate"):
        lo, hi = f_bounds
        mags = plan.magnitudes[plan.passive]
        assert np.all(mags >= lo - 1e-5) and np.all(mags <= hi + 1e-5), mags


@FAST
@given(
    p=st.one_of(points(0, 6), points(0, 6, elements=huge_float), arrays_any(), not_a_number),
    f_ext=forces_like,
    passive=masks,
    solver=st.sampled_from(CENTROID_SOLVERS),
)
def test_centroid_plan_is_finite_or_raises_force_plan_error(
    centroid_planners, p, f_ext, passive, solver
):
    planner = centroid_planners[solver]
    plan = call(planner.plan, p, f_ext, passive, errors=ForcePlanError)
    if plan is not None:
        par = planner.params
        check_plan(plan, np.asarray(p).shape[0], (par.f_min, par.f_max))


@FAST
@given(
    p=st.one_of(points(0, 6), points(0, 6, elements=huge_float), arrays_any(), not_a_number),
    n=st.one_of(st.integers(0, 6).flatmap(unit_vectors), arrays_any(), not_a_number),
    w_ext=st.one_of(
        hnp.arrays(np.float64, 6, elements=sane_float),
        hnp.arrays(np.float64, 6, elements=huge_float),
        arrays_any(),
    ),
    p_ref=st.one_of(st.none(), arrays_any((3,)), hnp.arrays(np.float64, 3, elements=huge_float)),
    passive=masks,
    solver=st.sampled_from(CONE_SOLVERS),
)
def test_cone_plan_is_finite_or_raises_force_plan_error(
    cone_planners, p, n, w_ext, p_ref, passive, solver
):
    planner = cone_planners[solver]
    plan = call(planner.plan, p, n, w_ext, p_ref, passive, errors=ForcePlanError)
    if plan is not None:
        check_plan(plan, np.asarray(p).shape[0], None)
        if plan.cone_margin is not None:
            # NaN only where no forces were planned (documented: fewer than 2 passive contacts)
            no_plan = plan.status == "too-few-contacts" or not plan.passive.any()
            assert not math.isnan(plan.cone_margin) or no_plan


@FAST
@given(grasp=degenerate_grasps(), f_ext=hnp.arrays(np.float64, 3, elements=sane_float))
def test_planners_on_degenerate_grasps_give_a_status_not_an_error(
    centroid_planners, cone_planners, grasp, f_ext
):
    kind, p, n = grasp
    for planner in centroid_planners.values():
        plan = planner.plan(p, f_ext)
        check_plan(plan, len(p), None)
        if kind == "one":
            assert plan.status == "too-few-contacts"
        if kind == "coincident":
            assert plan.status == "degenerate"
        assert np.all(plan.magnitudes >= 0)
    w = np.r_[f_ext, 0.0, 0.0, 0.0]
    for planner in cone_planners.values():
        check_plan(planner.plan(p, n, w), len(p), None)


def test_planners_on_empty_contact_sets(centroid_planners, cone_planners):
    empty = np.zeros((0, 3))
    for planner in centroid_planners.values():
        plan = planner.plan(empty, np.zeros(3))
        assert plan.status == "too-few-contacts" and plan.magnitudes.shape == (0,)
    for planner in cone_planners.values():
        plan = planner.plan(empty, empty, np.zeros(6))
        assert plan.status == "too-few-contacts" and plan.magnitudes.shape == (0,)


def _fields_of(cls):
    return [f.name for f in dataclasses.fields(cls)]


@FAST
@given(
    field=st.sampled_from(_fields_of(CentroidParams)),
    value=st.one_of(bad_scalar, st.floats(1e3, 1e300), st.booleans()),
)
def test_centroid_params_reject_bad_values(field, value):
    params = call(CentroidParams, **{field: value}, name=field, errors=ForcePlanError)
    if params is not None:
        planner = CentroidForcePlanner(params)
        plan = call(
            planner.plan, np.eye(3) * 0.02, np.array([0.0, 0.0, -0.3]), errors=ForcePlanError
        )
        if plan is not None:
            check_plan(plan, 3, (params.f_min, params.f_max))


@FAST
@given(
    field=st.sampled_from(_fields_of(FrictionConeParams)),
    value=st.one_of(bad_scalar, st.floats(1e3, 1e300), st.booleans(), st.text(max_size=3)),
)
def test_cone_params_reject_bad_values(field, value):
    params = call(FrictionConeParams, **{field: value}, name=field, errors=ForcePlanError)
    if params is not None:
        p = np.array([[0.02, 0, 0], [-0.01, 0.017, 0], [-0.01, -0.017, 0]])
        n = -p / np.linalg.norm(p, axis=1, keepdims=True)
        w = np.r_[0.0, 0.0, -0.3, 0.0, 0.0, 0.0]
        plan = call(FrictionConePlanner(params).plan, p, n, w, errors=ForcePlanError)
        if plan is not None:
            check_plan(plan, 3, None)


@FAST
@given(
    field=st.sampled_from(_fields_of(OSQPSettings)),
    value=st.one_of(bad_scalar, st.integers(-3, 3), st.floats(1e3, 1e300), st.booleans()),
)
def test_osqp_settings_are_validated(field, value):
    settings_ = call(OSQPSettings, **{field: value}, name=field, errors=ForcePlanError)
    if settings_ is None:
        return
    p = np.array([[0.02, 0, 0], [-0.01, 0.017, 0], [-0.01, -0.017, 0]])
    n = -p / np.linalg.norm(p, axis=1, keepdims=True)
    for solver in ("osqp-persistent", "closed-form"):
        planner = CentroidForcePlanner(solver=solver, osqp_settings=settings_)
        plan = call(planner.plan, p, np.array([0.0, 0.0, -30.0]), errors=ForcePlanError)
        if plan is not None:
            check_plan(plan, 3, (planner.params.f_min, planner.params.f_max))
    planner = FrictionConePlanner(solver="osqp-persistent", osqp_settings=settings_)
    plan = call(planner.plan, p, n, np.r_[0.0, 0.0, -0.3, 0.0, 0.0, 0.0], errors=ForcePlanError)
    if plan is not None:
        check_plan(plan, 3, None)


@pytest.mark.parametrize("cls", [CentroidForcePlanner, FrictionConePlanner])
def test_planner_constructors_reject_bad_arguments(cls):
    assert_raises(cls, params=object(), errors=ForcePlanError, name="params")
    assert_raises(cls, solver="no-such-solver", errors=ForcePlanError, name="solver")
    assert_raises(cls, solver=None, errors=ForcePlanError, name="solver")


# --------------------------------------------------------------------------------------------
# the plant boundary: check_command, MujocoPlant, GeometricPlant, ObjectSpec, noise, faults


@pytest.fixture(scope="module")
def sim_hand():
    return mounted_hand("shadow")


@pytest.fixture(scope="module")
def mujoco_plant(sim_hand):
    return MujocoPlant(sim_hand, on_warning="count")


@pytest.fixture(scope="module")
def geometric_plant(sim_hand):
    return GeometricPlant(sim_hand)


command_targets = st.one_of(
    arrays_any((22,)),
    arrays_any((22,), elements=huge_float),
    wrong_shape((22,)),
    st.builds(lambda a: a, st.just(np.zeros(22)).flatmap(poisoned)),
    not_a_number,
    st.lists(st.text(max_size=1), min_size=22, max_size=22),
)
not_commands = st.one_of(not_a_number, arrays_any((22,)), st.integers())


@FAST
@given(q=command_targets)
def test_check_command_clamps_finite_targets_or_raises_plant_error(sim_hand, q):
    out = call(check_command, Command(q), 22, sim_hand.lower, sim_hand.upper, errors=PlantError)
    if out is not None:
        q_out, clamped = out
        assert q_out.shape == (22,) and finite(q_out)
        assert np.all(q_out >= sim_hand.lower) and np.all(q_out <= sim_hand.upper)
        assert 0 <= clamped <= 22


@FAST
@given(command=not_commands)
def test_check_command_rejects_what_is_not_a_command(sim_hand, command):
    assert_raises(check_command, command, 22, sim_hand.lower, sim_hand.upper, errors=PlantError)


def _plant_state(plant):
    if isinstance(plant, MujocoPlant):
        return plant.data.ctrl.copy(), float(plant.data.time)
    return plant.q_target.copy(), float(plant.t)


@FAST
@given(q=command_targets, backend=st.sampled_from(["mujoco", "geometric"]), step=st.booleans())
def test_plants_never_take_a_non_finite_target(mujoco_plant, geometric_plant, q, backend, step):
    plant = mujoco_plant if backend == "mujoco" else geometric_plant
    ctrl_before, t_before = _plant_state(plant)
    fn = plant.step if step else plant.apply
    result = call(fn, Command(q), errors=PlantError)
    ctrl, t = _plant_state(plant)
    assert finite(ctrl)
    assert np.all(ctrl >= plant.hand.lower) and np.all(ctrl <= plant.hand.upper)
    if result is None and not _accepted(q):
        np.testing.assert_array_equal(ctrl, ctrl_before)  # rejected: nothing applied ...
        assert t == t_before  # ... nor stepped
    if isinstance(plant, MujocoPlant):
        assert finite(plant.data.qpos) and finite(plant.data.qvel)


def _accepted(q) -> bool:
    try:
        a = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == (22,) and finite(a)


@FAST
@given(command=not_commands, backend=st.sampled_from(["mujoco", "geometric"]))
def test_plants_reject_what_is_not_a_command(mujoco_plant, geometric_plant, command, backend):
    plant = mujoco_plant if backend == "mujoco" else geometric_plant
    ctrl_before, t_before = _plant_state(plant)
    assert_raises(plant.apply, command, errors=PlantError)
    if command is not None:  # step(None) steps without a new command
        assert_raises(plant.step, command, errors=PlantError)
    ctrl, t = _plant_state(plant)
    np.testing.assert_array_equal(ctrl, ctrl_before)
    assert t == t_before


poses = st.one_of(
    st.none(),
    arrays_any((4, 4)),
    wrong_shape((4, 4)),
    st.just(np.eye(4)).flatmap(poisoned),
    st.just(np.diag([2.0, 1.0, 1.0, 1.0])),
    st.just(np.diag([-1.0, 1.0, 1.0, 1.0])),
    not_a_number,
)
seeds = st.one_of(st.integers(0, 2**32), st.integers(-5, -1), st.floats(), not_a_number)


@SLOW
@given(
    q=st.one_of(command_targets, st.just(None)),
    T=poses,
    seed=seeds,
    backend=st.sampled_from(["mujoco", "geometric"]),
)
def test_plant_reset_works_or_raises_plant_error(
    mujoco_plant, geometric_plant, q, T, seed, backend
):
    plant = mujoco_plant if backend == "mujoco" else geometric_plant
    q0 = plant.hand.neutral() if q is None else q
    if call(plant.reset, q0, T, seed, errors=(PlantError, HandModelError)) is None:
        plant.reset(plant.hand.neutral())  # a failed reset must leave a plant that resets
    obs = plant.observe()
    assert obs.is_finite()
    assert finite(_plant_state(plant)[0])


object_fields = {
    "shape": st.one_of(
        st.sampled_from(["sphere", "ellipsoid", "cylinder", "capsule"]),
        st.text(max_size=3),
        not_a_number,
    ),
    "size": st.one_of(
        st.lists(st.one_of(st.floats(0.005, 0.05), bad_scalar), min_size=0, max_size=4).map(tuple),
        bad_scalar,
        st.floats(0.005, 0.05),
    ),
    "mass": st.one_of(bad_scalar, st.floats(0.01, 1.0)),
    "friction": st.one_of(bad_scalar, st.floats(0.1, 2.0)),
    "torsional_friction": st.one_of(bad_scalar, st.floats(0.0, 0.01)),
    "condim": st.one_of(st.integers(-1, 7), not_a_number, st.floats(3, 4)),
}


@FAST
@given(data=st.data(), fields=st.sets(st.sampled_from(sorted(object_fields)), min_size=1))
def test_object_spec_works_or_raises_plant_error(data, fields):
    kwargs = {f: data.draw(object_fields[f], label=f) for f in sorted(fields)}
    spec = call(ObjectSpec, **kwargs, errors=PlantError)
    if spec is not None:
        assert all(math.isfinite(s) and s > 0 for s in spec.size)
        assert math.isfinite(spec.mass) and spec.mass > 0
        assert math.isfinite(spec.bounding_radius) and finite(spec.inertia())


@FAST
@given(
    field=st.sampled_from([f.name for f in dataclasses.fields(SensorNoise)]),
    value=st.one_of(bad_scalar, st.floats(0.0, 1.0), st.booleans()),
)
def test_sensor_noise_works_or_raises_plant_error(field, value):
    noise = call(SensorNoise, **{field: value}, name=field, errors=PlantError)
    if noise is not None:
        for name in ("contact_position", "normal_force", "object_position"):
            assert math.isfinite(noise.sigma(name)) and noise.sigma(name) >= 0


fault_fields = {
    "dropouts": st.one_of(
        st.lists(
            st.builds(
                Dropout,
                finger=st.one_of(st.sampled_from(["th", "ff"]), st.text(max_size=2), st.none()),
                t_start=st.one_of(st.floats(0, 1), bad_scalar),
                t_end=st.one_of(st.floats(0, 2), bad_scalar),
            ),
            max_size=2,
        ).map(tuple),
        not_a_number,
    ),
    "dropout_rate": st.one_of(st.floats(0, 1), bad_scalar, st.floats(1.01, 10)),
    "spike_rate": st.one_of(st.floats(0, 1), bad_scalar, st.floats(1.01, 10)),
    "spike_magnitude": st.one_of(st.floats(-5, 5), bad_scalar),
    "position_bias": st.one_of(
        arrays_any((3,)).map(tuple), st.lists(any_float, max_size=4).map(tuple), not_a_number
    ),
    "position_bias_by_finger": st.one_of(
        st.lists(
            st.tuples(
                st.one_of(st.sampled_from(["th", "mf"]), st.text(max_size=2)),
                st.one_of(arrays_any((3,)).map(tuple), not_a_number),
            ),
            max_size=2,
        ).map(tuple),
        not_a_number,
    ),
}


@FAST
@given(data=st.data(), fields=st.sets(st.sampled_from(sorted(fault_fields)), min_size=1))
def test_sensing_faults_work_or_raise_plant_error(sim_hand, data, fields):
    kwargs = {f: data.draw(fault_fields[f], label=f) for f in sorted(fields)}
    faults = call(SensingFaults, **kwargs, errors=PlantError)
    if faults is None:
        return
    plant = call(GeometricPlant, sim_hand, faults=faults, errors=PlantError)
    if plant is None:
        return
    g = _grasp(sim_hand, plant)
    plant.reset(g.q, seed=3)
    for _ in range(3):
        obs = plant.observe()
        assert obs.is_finite(), "faults must never make a reading non-finite"
        plant.step(Command(g.q))


_GRASPS: dict = {}


def _grasp(hand, plant):
    key = id(hand)
    if key not in _GRASPS:
        _GRASPS[key] = find_grasp(hand, plant.object, plant.T_world_object0)
    return _GRASPS[key]


geometric_kwargs = {
    "control_dt": st.one_of(bad_scalar, st.floats(1e-4, 0.02)),
    "stiffness": st.one_of(bad_scalar, st.floats(10, 1e5)),
    "lag": st.one_of(bad_scalar, st.floats(0, 0.1)),
    "gravity": st.one_of(arrays_any((3,)).map(tuple), arrays_any(), not_a_number),
    "iterations": st.one_of(st.integers(-2, 10), bad_scalar, st.floats(1, 5)),
    "drop_fall": st.one_of(bad_scalar, st.floats(0.001, 0.1)),
    "drop_gap": st.one_of(bad_scalar, st.floats(0.001, 0.1)),
    "T_world_object": poses,
    "noise": st.one_of(st.none(), st.just(SensorNoise.off()), not_a_number),
    "obj": st.one_of(st.none(), st.just(ObjectSpec("cylinder", (0.02, 0.015))), not_a_number),
}


@SLOW
@given(data=st.data(), fields=st.sets(st.sampled_from(sorted(geometric_kwargs)), min_size=1))
def test_geometric_plant_arguments_are_validated(sim_hand, data, fields):
    kwargs = {f: data.draw(geometric_kwargs[f], label=f) for f in sorted(fields)}
    plant = call(GeometricPlant, sim_hand, **kwargs, errors=PlantError)
    if plant is None:
        return
    plant.release_object()
    for _ in range(3):
        plant.step(Command(sim_hand.neutral()))
        assert plant.observe().is_finite()
        truth = plant.truth()
        assert finite(truth.T_world_object) and isinstance(truth.dropped, bool)


MUJOCO_BAD_KWARGS = [
    {"obj": "sphere"},
    {"noise": 0.003},
    {"faults": {"dropout_rate": 0.1}},
    {"control_dt": 0.0},
    {"control_dt": NAN},
    {"control_dt": "5 ms"},
    {"control_dt": 0.0025},
    {"on_warning": "ignore"},
    {"drop_fall": NAN},
    {"drop_fall": -0.01},
    {"drop_gap": "far"},
    {"T_world_object": np.full((4, 4), NAN)},
    {"T_world_object": np.eye(3)},
]


@pytest.mark.parametrize("kwargs", MUJOCO_BAD_KWARGS, ids=lambda k: next(iter(k)))
def test_mujoco_plant_arguments_are_validated(sim_hand, kwargs):
    assert_raises(MujocoPlant, sim_hand, **kwargs, errors=PlantError, name=next(iter(kwargs)))


def test_mujoco_plant_rejects_a_hand_that_is_not_a_hand_model():
    assert_raises(MujocoPlant, "shadow", errors=PlantError, name="hand")
    assert_raises(GeometricPlant, None, errors=PlantError, name="hand")


# --------------------------------------------------------------------------------------------
# the controller: observations in, commands out


@pytest.fixture(scope="module")
def grasped(sim_hand, mujoco_plant):
    """(grasp, observation): the module's MuJoCo plant after 40 cycles of holding the sphere."""
    plant = mujoco_plant
    grasp = find_grasp(sim_hand, plant.object, plant.T_world_object0)
    plant.reset(grasp.q, seed=1)
    ctrl = _controller(sim_hand, grasp)
    for _ in range(40):
        plant.step(ctrl.step(plant.observe()))
    obs = plant.observe()
    assert obs.is_finite() and obs.in_contact.sum() >= 2, obs.in_contact
    return grasp, obs


def _controller(hand, grasp, params=None, dt=0.005):
    ctrl = LocalManipulationController(hand, dt, params, q_rest=grasp.q)
    ctrl.reset(grasp.q)
    ctrl.set_roles(passive=grasp.fingers)
    return ctrl


def _primed(hand, grasped, params=None):
    """A controller that has run one good cycle: (controller, its last command (22,))."""
    grasp, obs = grasped
    ctrl = _controller(hand, grasp, params)
    q_prev = ctrl.step(obs).q_target.copy()
    assert finite(q_prev)
    return ctrl, q_prev


OBS_FIELDS = ("t", "q", "dq", "p_world_contact", "n_world_contact", "f_normal", "T_world_object")


# The two observation fuzzers below draw from ``st.data()`` rather than being ``@st.composite``:
# a composite's ``draw`` takes no ``label`` on newer hypothesis (6.177 rejects it), and the
# labels are what makes a falsifying example readable (which field, which kind of value).


def draw_poisoned_observation(data, obs: Observation):
    """``obs`` with one reading (of a finger in contact, for contact arrays) NaN or +-inf, drawn
    with ``data`` (``st.data()``): (the field, the observation)."""
    draw = data.draw
    field = draw(st.sampled_from(OBS_FIELDS), label="field")
    bad = draw(bad_float, label="value")
    if field == "t":
        return field, dataclasses.replace(obs, t=bad)
    arr = np.array(getattr(obs, field), dtype=float, copy=True)
    if field in ("p_world_contact", "n_world_contact"):
        row = draw(st.sampled_from(np.flatnonzero(obs.in_contact).tolist()))
        arr[row, draw(st.integers(0, 2))] = bad
    else:
        flat = arr.reshape(-1)
        flat[draw(st.integers(0, flat.size - 1))] = bad
    return field, dataclasses.replace(obs, **{field: arr})


def assert_rejected(ctrl, obs, q_prev):
    """``obs`` is refused: the last safe command again, finite, and counted."""
    before = ctrl.stats["rejected_observations"]
    command = ctrl.step(obs)
    assert isinstance(command, Command)
    assert finite(command.q_target), "NaN reached a Command"
    np.testing.assert_array_equal(command.q_target, q_prev)
    assert ctrl.stats["rejected_observations"] == before + 1


@FAST
@given(data=st.data())
def test_controller_rejects_non_finite_observations(sim_hand, grasped, data):
    field, bad_obs = draw_poisoned_observation(data, grasped[1])
    ctrl, q_prev = _primed(sim_hand, grasped)
    assert_rejected(ctrl, bad_obs, q_prev)
    # and carries on with the next good observation
    assert finite(ctrl.step(grasped[1]).q_target)


def test_controller_rejects_a_contact_without_a_position(sim_hand, grasped):
    grasp, obs = grasped
    free = np.flatnonzero(~obs.in_contact)
    assert free.size, "every finger touches; the test needs a free one"
    c = obs.in_contact.copy()
    c[free[0]] = True  # claims contact, but p and n are NaN
    ctrl, q_prev = _primed(sim_hand, grasped)
    assert_rejected(ctrl, dataclasses.replace(obs, in_contact=c), q_prev)


def _bad_shape_observation(obs: Observation, field: str):
    nf = len(obs.fingers)
    replacements = {
        "q": obs.q[:-1],
        "dq": np.zeros(3),
        "in_contact": np.ones(nf - 1, dtype=bool),
        "p_world_contact": np.zeros((nf - 1, 3)),
        "n_world_contact": np.zeros((nf, 2)),
        "f_normal": np.zeros(nf + 2),
        "T_world_object": np.eye(3),
        "t": None,
        "t_text": "0.1 s",
        "q_text": ["0"] * obs.q.size,
    }
    key = field.split("_text")[0] if field.endswith("_text") else field
    return dataclasses.replace(obs, **{key: replacements[field]})


_WRONG_SHAPE_BUGS: dict[str, str] = {}  # all fixed in control._finite_observation


@pytest.mark.parametrize(
    "field",
    [
        pytest.param(f, marks=pytest.mark.xfail(strict=True, reason=_WRONG_SHAPE_BUGS[f]))
        if f in _WRONG_SHAPE_BUGS
        else f
        for f in (
            "q",
            "dq",
            "in_contact",
            "p_world_contact",
            "n_world_contact",
            "f_normal",
            "T_world_object",
            "t",
            "t_text",
            "q_text",
        )
    ],
)
def test_controller_rejects_malformed_observations(sim_hand, grasped, field):
    """A malformed observation is refused like a non-finite one (or raises a ControlError)."""
    ctrl, q_prev = _primed(sim_hand, grasped)
    bad = _bad_shape_observation(grasped[1], field)
    try:
        assert_rejected(ctrl, bad, q_prev)
    except HandctlError as exc:
        assert str(exc).strip()


def draw_absurd_observation(data, obs: Observation):
    """``obs`` with finite but absurd readings: huge numbers, a non-rigid pose, zero normals,
    negative forces, contact flags flipped (where the readings exist), drawn with ``data``
    (``st.data()``, see draw_poisoned_observation)."""
    draw = data.draw
    out = {}
    nf = len(obs.fingers)
    fields = OBS_FIELDS[1:-1]  # T_world_object: see test_non_rigid_object_poses_...
    for field in draw(st.sets(st.sampled_from(fields), min_size=1), label="fields"):
        arr = np.array(getattr(obs, field), dtype=float, copy=True)
        kind = draw(st.sampled_from(["huge", "zero", "negative", "scaled"]), label=field)
        finite_rows = np.isfinite(arr) if arr.ndim else np.array(True)
        if kind == "huge":
            value = draw(st.floats(1e3, 1e150) | st.floats(-1e150, -1e3))
            arr = np.where(finite_rows, value, arr)
        elif kind == "zero":
            arr = np.where(finite_rows, 0.0, arr)
        elif kind == "negative":
            arr = np.where(finite_rows, -np.abs(arr) - 1.0, arr)
        else:
            arr = np.where(finite_rows, arr * draw(st.floats(-1e6, 1e6)), arr)
        out[field] = arr
    if draw(st.booleans(), label="drop contacts"):
        out["in_contact"] = obs.in_contact & draw(hnp.arrays(np.bool_, nf), label="keep")
    return dataclasses.replace(obs, **out)


def assert_safe(hand, command):
    q = command.q_target
    assert finite(q), "NaN reached a Command"
    assert np.all(q >= hand.lower) and np.all(q <= hand.upper)


_ABSURD_BUG = (
    "control: finite but absurd observations (a zero or scaled rotation in T_world_object, "
    "huge forces) drive the pose filter / force law to NaN, which reaches the command"
)


@FAST
@given(data=st.data())
def test_finite_but_absurd_observations_give_safe_commands(sim_hand, grasped, data):
    ctrl, _ = _primed(sim_hand, grasped)
    for _ in range(3):
        assert_safe(sim_hand, ctrl.step(draw_absurd_observation(data, grasped[1])))
    assert_safe(sim_hand, ctrl.step(grasped[1]))


def _control_fields(kind: str) -> list[str]:
    out = []
    for f in dataclasses.fields(ControlParams):
        default = getattr(ControlParams(), f.name)
        if kind == "number" and isinstance(default, (int, float)) and not isinstance(default, bool):
            out.append(f.name)
        elif kind == "tuple" and isinstance(default, tuple):
            out.append(f.name)
    return out


#: ControlParams fields that accept NaN, inf or negative values (bugs in control.py)
_UNCHECKED_NUMBERS: set[str] = set()  # all validated now (handctl.validation)


def _param_cases(fields, unchecked, what):
    return [
        pytest.param(
            f,
            marks=pytest.mark.xfail(
                strict=True, reason=f"ControlParams.{f} is not validated ({what})"
            ),
        )
        if f in unchecked
        else f
        for f in fields
    ]


@pytest.mark.parametrize(
    "field", _param_cases(_control_fields("number"), _UNCHECKED_NUMBERS, "NaN, inf, < 0")
)
def test_control_params_reject_non_finite_and_negative_numbers(field):
    for value in (NAN, INF, -INF, -1.0):
        assert_raises(ControlParams, **{field: value}, errors=ParameterError, name=field)


@pytest.mark.parametrize(
    "field",
    _param_cases(_control_fields("tuple"), set(), "NaN, wrong length"),
)
def test_control_params_reject_bad_vectors(field):
    default = getattr(ControlParams(), field)
    for value in ((NAN,) * len(default), (INF,) * len(default), default[:-1], "x"):
        assert_raises(ControlParams, **{field: value}, errors=ParameterError, name=field)


@pytest.mark.parametrize("cls", [ControlParams, EstimatorParams, ExplorationParams])
def test_params_reject_values_that_are_not_numbers(cls):
    for f in dataclasses.fields(cls):
        for value in ("x", None, object()):
            assert_raises(cls, **{f.name: value}, errors=ParameterError, name=f.name)


@FAST
@given(
    field=st.sampled_from(_fields_of(SlipParams)),
    value=any_field_value,
    cone=st.booleans(),
)
def test_slip_params_work_or_raise_parameter_error(field, value, cone):
    """Any value of any SlipParams field (with and without the cone plan on): the params, or
    a ParameterError naming the field."""
    base = {"cone_mu": 0.3} if cone and field != "cone_mu" else {}
    params = call(SlipParams, **base, **{field: value}, name=field, errors=ParameterError)
    if params is not None:
        assert isinstance(params, SlipParams)


@pytest.mark.parametrize(
    "field",
    [f.name for f in dataclasses.fields(ExplorationParams)],
)
def test_exploration_params_reject_non_finite_and_negative_numbers(field):
    for value in (NAN, INF, -1.0):
        assert_raises(ExplorationParams, **{field: value}, errors=ParameterError, name=field)


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(EstimatorParams)])
def test_estimator_params_reject_non_finite_and_negative_numbers(field):
    for value in (NAN, INF, -1.0):
        assert_raises(EstimatorParams, **{field: value}, errors=ParameterError, name=field)


def test_surface_explorer_rejects_unknown_estimators():
    assert_raises(SurfaceExplorer, StabilityObjective(), estimator="sgd", errors=ParameterError)


@SLOW
@given(
    field=st.sampled_from(["kp_position", "kd_position", "kp_force", "ki_force", "posture_gain"]),
    value=st.floats(1e3, 1e300),
)
def test_huge_gains_still_give_safe_commands(sim_hand, grasped, field, value):
    params = call(ControlParams, **{field: value}, errors=ParameterError)
    if params is None:
        return
    ctrl, _ = _primed(sim_hand, grasped, params)
    for _ in range(3):
        assert_safe(sim_hand, ctrl.step(grasped[1]))


@FAST
@given(dt=st.one_of(bad_float, st.floats(max_value=0.0), st.floats(1e-4, 0.05)))
def test_controller_period_is_validated(sim_hand, grasped, dt):
    ctrl = call(LocalManipulationController, sim_hand, dt, errors=ControlError, name="dt")
    if ctrl is not None:
        ctrl.reset(grasped[0].q)
        assert_safe(sim_hand, ctrl.step(grasped[1]))


@pytest.mark.parametrize("dt", [None, "5 ms", [0.005]], ids=repr)
def test_controller_period_that_is_not_a_number_raises_control_error(sim_hand, dt):
    assert_raises(LocalManipulationController, sim_hand, dt, errors=ControlError, name="dt")


_SINGULAR_POSE_BUG = (
    "control: a finite object pose with a singular rotation block (tracker garbage, or "
    "set_target(zeros)) is accepted; pin.log3 of it gives NaN, which reaches the command"
)


def _non_rigid(T: np.ndarray, kind: str) -> np.ndarray:
    T = T.copy()
    if kind == "zeros":
        return np.zeros((4, 4))
    if kind == "rank1":
        T[:3, :3] = np.outer([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    elif kind == "scaled":
        T[:3, :3] *= 3.0
    elif kind == "reflection":
        T[:3, 0] *= -1.0
    elif kind == "shear":
        T[0, 1] += 0.5
    elif kind == "bottom_row":
        T[3] = 1.0
    return T


_SINGULAR_POSE_FAILS: set[tuple[str, str]] = set()  # refused now (rigid-transform checks)


@pytest.mark.parametrize(
    "kind, where",
    [
        pytest.param(
            kind,
            where,
            marks=[pytest.mark.xfail(strict=True, reason=_SINGULAR_POSE_BUG)]
            if (kind, where) in _SINGULAR_POSE_FAILS
            else [],
        )
        for kind in ("zeros", "rank1", "scaled", "reflection", "shear", "bottom_row")
        for where in ("observation", "target")
    ],
)
def test_non_rigid_object_poses_are_refused_or_harmless(sim_hand, grasped, kind, where):
    """A finite pose that is no rigid transform: refused (ControlError / a rejected
    observation) or at least harmless (finite commands within the limits)."""
    ctrl, _ = _primed(sim_hand, grasped)
    obs = grasped[1]
    T = _non_rigid(obs.T_world_object, kind)
    if where == "target":
        if call(ctrl.set_target, T, errors=ControlError, name="target") is None:
            pass  # refused, or accepted: either way the next commands must be safe
        observations = [obs] * 3
    else:
        observations = [dataclasses.replace(obs, T_world_object=T)] * 3
    for o in observations:
        assert_safe(sim_hand, ctrl.step(o))


@st.composite
def rigid_poses(draw):
    w = draw(hnp.arrays(np.float64, 3, elements=st.floats(-3, 3)))
    p = draw(hnp.arrays(np.float64, 3, elements=st.floats(-1, 1)))
    from handctl.sim.sensing import rotation_exp

    T = np.eye(4)
    T[:3, :3] = rotation_exp(w)
    T[:3, 3] = p
    return T


@FAST
@given(
    T=st.one_of(
        rigid_poses(),
        arrays_any((4, 4), elements=bad_float),
        wrong_shape((4, 4)),
        st.just(np.eye(4)).flatmap(poisoned),
    ),
    v=st.one_of(arrays_any((3,)), wrong_shape((3,))),
    finger=finger_names,
    q=st.one_of(arrays_any((22,)), wrong_shape((22,))),
)
def test_controller_setters_work_or_raise(sim_hand, grasped, T, v, finger, q):
    ctrl, _ = _primed(sim_hand, grasped)
    call(ctrl.set_target, T, errors=ControlError)
    call(ctrl.set_tangent_velocity, finger, v, errors=(ControlError, HandModelError))
    call(ctrl.set_approach, finger, v, errors=(ControlError, HandModelError))
    call(ctrl.set_roles, passive=[finger], errors=(ControlError, HandModelError))
    call(ctrl.reset, q, errors=HandModelError)
    assert_safe(sim_hand, ctrl.step(grasped[1]))


# --------------------------------------------------------------------------------------------
# synthesis.py: the initial grasp (only the validation paths: a search takes seconds)


@FAST
@given(
    field=st.sampled_from([f.name for f in dataclasses.fields(GraspSynthesisParams)]),
    value=st.one_of(bad_scalar, st.booleans(), st.floats(2.0, 1e300)),
)
def test_grasp_synthesis_params_are_validated(field, value):
    call(GraspSynthesisParams, **{field: value}, name=field, errors=HandctlError)


@FAST
@given(
    radius=st.one_of(bad_scalar, st.just(0.025)),
    fingers=st.one_of(
        st.just(("th", "ff", "mf", "rf")),
        st.lists(finger_names, max_size=4).map(tuple),
        st.just(("th", "th", "ff")),
        st.just(("th", "ff")),
        not_a_number,
    ),
    q_rest=st.one_of(st.none(), arrays_any(), not_a_number),
    seed=seeds,
)
def test_grasp_synthesis_rejects_bad_arguments(shadow, radius, fingers, q_rest, seed):
    good = (
        radius == 0.025
        and fingers == ("th", "ff", "mf", "rf")
        and q_rest is None
        and isinstance(seed, int)
        and seed >= 0
    )
    assume(not good)  # a valid call starts a search of seconds
    assert_raises(synthesize_sphere_grasp, shadow, radius, fingers, q_rest, seed=seed, cache=False)


@FAST
@given(
    field=st.sampled_from(_fields_of(GaitParams)),
    value=any_field_value,
)
def test_gait_params_work_or_raise_parameter_error(field, value):
    # every field of the finger gait's parameters, any value: the parameters, or a
    # ParameterError that names the field
    call(GaitParams, **{field: value}, name=field, errors=ParameterError)
