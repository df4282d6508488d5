"""The parameter-constraint layer (tuning.constraints): validity, exact round
trip, frozen subsets, finite gradients at and beyond the bounds — for the
paper's gains and for the signed / bounded / frozen entries of the
swing-aware laws' parameters (k_swing, lam, schedule)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cranejax
from cranejax.control.scheduled import SCHEDULED
from tuning.constraints import Z_MAX, ParamSpace, entry_names, expand, flat

jax.config.update("jax_enable_x64", True)

PAPER = cranejax.build_controller("proposed")
SWING = cranejax.build_controller("swing_feedback", k_swing=[2.0, -1.0])
COUPLING = cranejax.build_controller("enhanced_coupling", lam=[-0.5, -0.2])
SCHED = cranejax.build_controller("scheduled", k_swing=[2.0, 1.0],
                                  schedule=np.random.default_rng(3).normal(0.0, 0.3, (17, 8)))


def flat_leaves(c):
    """The tunable entries of controller ``c`` as one traced vector (entry_names order)."""
    g = c.gains
    parts = [jnp.ravel(getattr(g, f)) for f in ("kp", "kv1", "kv2", "phi", "mv", "km1", "km2", "kl")]
    parts += [jnp.ravel(getattr(c, n)) for n in type(c).PARAMS if n != "gains"]
    return jnp.concatenate(parts)


SPACES = [
    (PAPER, dict(transform="exp")),
    (PAPER, dict(transform="softplus")),
    (PAPER, dict(transform="exp", upper={"kp": [100.0, 200.0, 1000.0], "km2": 1.0}, lower={"phi": 0.01})),
    (PAPER, dict(transform="softplus", upper={"kv1": 50.0, "mv[1]": 3.0}, frozen=["kl", "km1"])),
    (PAPER, dict(transform="exp", free=["kp", "phi.x", "km2"])),
    (SWING, dict()),  # signed, unbounded: scaled identity
    (SWING, dict(lower={"k_swing.theta_s": 0.0}, upper={"k_swing.theta_s": 10.0}, frozen=["kl"])),  # one bounded
    (COUPLING, dict(lower={"lam": [-2.0, -1.0]}, upper={"lam": [0.0, 0.5]}, transform="softplus")),
    (SCHED, dict(frozen=["kl", "schedule.k_swing[1]"], lower={"schedule[0]": -1.0}, upper={"schedule[0]": 1.0},
                 scale_floor=0.5)),
    (SCHED, dict(free=["schedule[3][7]", "k_swing[1]", "kp.l"])),
]
IDS = ["paper-exp", "paper-softplus", "paper-bounded", "paper-frozen", "paper-subset", "swing", "swing-bounded",
       "coupling-bounded", "scheduled", "scheduled-subset"]


def test_entry_names_and_expand():
    names = entry_names()
    assert len(names) == 18 and names[0] == "kp[0]" and names[-1] == "kl"
    assert expand("kp") == ["kp[0]", "kp[1]", "kp[2]"]
    assert expand("phi.l") == ["phi[2]"] and expand("mv[1]") == ["mv[1]"] and expand("km1") == ["km1"]
    for bad in ("kq", "kp[3]", "km1[0]", "kp.y", "", "k_swing"):
        with pytest.raises(ValueError):
            expand(bad)
    assert entry_names(SWING)[18:] == ["k_swing[0]", "k_swing[1]"]
    assert expand("k_swing.x", SWING) == ["k_swing[1]"] and expand("k_swing", SWING) == ["k_swing[0]", "k_swing[1]"]
    assert expand("lam[0]", COUPLING) == ["lam[0]"] and expand("lam.theta_s", COUPLING) == ["lam[0]"]
    assert len(entry_names(SCHED)) == 156 and len(expand("schedule", SCHED)) == 136
    row = SCHEDULED.index("kv1[2]")
    assert expand("schedule.kv1[2]", SCHED) == [f"schedule[{row}][{j}]" for j in range(8)] == expand(f"schedule[{row}]", SCHED)
    assert expand("schedule[16][7]", SCHED) == ["schedule[16][7]"] == expand("schedule.k_swing[1][7]", SCHED)
    for bad in ("k_swing.l", "k_swing[2]", "schedule[17]", "schedule[0][8]", "schedule.kp", "schedule.foo[1]",
                "lam", "schedule[0][0][0]"):
        with pytest.raises(ValueError):
            expand(bad, SCHED)


@pytest.mark.parametrize("base,spec", SPACES, ids=IDS)
def test_round_trip_exact(base, spec):
    space = ParamSpace(base, **spec)
    z = space.from_controller(base)
    back = space.to_controller(jnp.asarray(z, jnp.float64))
    np.testing.assert_allclose(flat(back), flat(base), rtol=1e-13, atol=1e-15)
    assert type(back) is type(base) and back.estimator == base.estimator
    # and z -> controller -> z for random interior z
    rng = np.random.default_rng(0)
    z = rng.normal(0.0, 2.0, space.size)
    z2 = space.from_controller(space.to_controller(jnp.asarray(z)))
    np.testing.assert_allclose(z2, z, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("base,spec", SPACES, ids=IDS)
def test_always_valid_and_finite_gradients(base, spec):
    space = ParamSpace(base, **spec)
    f = lambda z: flat_leaves(space.to_controller(z))
    values = jnp.asarray([-1e6, -Z_MAX, -5.0, 0.0, 5.0, Z_MAX, 1e6])
    zs = jnp.broadcast_to(values[:, None], (values.shape[0], space.size))
    v = np.asarray(jax.jit(jax.vmap(f))(zs))
    names = entry_names(base)
    idx = [names.index(e) for e in space.names]
    assert np.all(np.isfinite(v)) and np.all(v[:, :18] > 0)  # the gains
    assert np.all(v[:, idx] >= space.lower) and np.all(v[:, idx] <= space.upper)
    frozen = [i for i in range(len(names)) if i not in idx]
    np.testing.assert_array_equal(v[:, frozen], np.broadcast_to(flat(base)[frozen], (len(values), len(frozen))))
    cranejax.Gains.from_dict(space.to_controller(zs[0]).gains.to_dict())  # a valid controller input (validated)
    for jac in (jax.jacfwd, jax.jacrev):
        J = np.asarray(jax.jit(jax.vmap(jac(f)))(zs))
        assert np.all(np.isfinite(J))


def test_gains_at_bounds_map_to_finite_z():
    d = cranejax.PAPER_GAINS.to_dict()
    d["kp"] = [1.0, 100.0, 50.0]
    base = PAPER.replace(gains=cranejax.Gains.from_dict(d))
    space = ParamSpace(base, transform="exp", upper={"kp": 100.0}, lower={"kp": 1.0})
    z = space.from_controller(base)
    assert np.all(np.isfinite(z))
    back = flat(space.to_controller(jnp.asarray(z)))
    np.testing.assert_allclose(back[:3], [1.0, 100.0, 50.0], rtol=1e-12)
    grad = jax.grad(lambda z: jnp.sum(space.to_controller(z).gains.kp))(jnp.asarray(z))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_signed_at_bounds_map_to_finite_z():
    base = SWING.replace(k_swing=np.array([-3.0, 4.0]))
    space = ParamSpace(base, free=["k_swing"], lower={"k_swing": -3.0}, upper={"k_swing": 4.0})
    z = space.from_controller(base)
    np.testing.assert_array_equal(z, [-Z_MAX, Z_MAX])
    np.testing.assert_allclose(np.asarray(space.to_controller(jnp.asarray(z)).k_swing), [-3.0, 4.0], rtol=1e-13)
    grad = jax.grad(lambda z: jnp.sum(space.to_controller(z).k_swing))(jnp.asarray(z))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_signed_identity_scale():
    """g = base + max(|base|, scale_floor)·z: a unit step is |base| (relative) or scale_floor near 0."""
    base = SCHED.replace(k_swing=np.array([2.0, 0.05]))
    space = ParamSpace(base, free=["k_swing", "schedule[0][0]"], scale_floor=0.5)
    z = np.ones(3)
    c = space.to_controller(jnp.asarray(z))
    np.testing.assert_allclose(np.asarray(c.k_swing), [2.0 + 2.0, 0.05 + 0.5], rtol=1e-14)
    assert float(c.schedule[0, 0]) == pytest.approx(float(base.schedule[0, 0]) + max(abs(base.schedule[0, 0]), 0.5))
    J = np.asarray(jax.jacfwd(lambda z: space.to_controller(z).k_swing)(jnp.asarray(z)))
    np.testing.assert_allclose(np.diag(J[:, :2]), [2.0, 0.5], rtol=1e-14)


def test_frozen_entries_are_held_and_get_no_parameter():
    base = PAPER
    space = ParamSpace(base, frozen=["kl", "kp.l", "mv"])
    assert space.size == 18 - 1 - 1 - 3
    assert "kl" not in space.names and "kp[2]" not in space.names and "mv[0]" not in space.names
    z = jnp.asarray(np.random.default_rng(1).normal(size=space.size))
    g = space.to_controller(z).gains
    assert float(g.kl) == float(base.gains.kl) and float(g.kp[2]) == float(base.gains.kp[2])
    np.testing.assert_array_equal(np.asarray(g.mv), np.asarray(base.gains.mv))
    grad = jax.grad(lambda z: jnp.sum(flat_leaves(space.to_controller(z))))(z)
    assert grad.shape == (space.size,)
    only = ParamSpace(free=["km1"])
    assert only.names == ["km1"]
    sched = ParamSpace(SCHED, frozen=["kp", "kv1", "kv2", "phi", "mv", "km1", "km2", "kl", "k_swing"])
    assert sched.size == 136 and sched.names[0] == "schedule[0][0]"
    c = sched.to_controller(jnp.zeros(136))
    np.testing.assert_array_equal(np.asarray(c.k_swing), np.asarray(SCHED.k_swing))
    np.testing.assert_allclose(np.asarray(c.schedule), np.asarray(SCHED.schedule), rtol=1e-15)


def test_traceable_under_jit_and_vmap():
    space = ParamSpace(upper={"kp": 1000.0})
    zs = jnp.asarray(np.random.default_rng(2).normal(size=(4, space.size)))
    kp = jax.jit(jax.vmap(lambda z: space.to_controller(z).gains.kp))(zs)
    assert kp.shape == (4, 3) and np.all(np.asarray(kp) <= 1000.0)
    assert space.to_controller(zs[0].astype(jnp.float32)).gains.kp.dtype == jnp.float32
    sched = ParamSpace(SCHED)
    zs = jnp.asarray(np.random.default_rng(4).normal(size=(3, sched.size)))
    w = jax.jit(jax.vmap(lambda z: sched.to_controller(z).schedule))(zs)
    assert w.shape == (3, 17, 8)
    assert sched.to_controller(zs[0].astype(jnp.float32)).schedule.dtype == jnp.float32


def test_invalid_specs():
    with pytest.raises(ValueError, match="transform"):
        ParamSpace(transform="tanh")
    with pytest.raises(ValueError, match="floor"):
        ParamSpace(floor=0.0)
    with pytest.raises(ValueError, match="scale_floor"):
        ParamSpace(SWING, scale_floor=-1.0)
    with pytest.raises(ValueError, match=r"kp\[0\]"):
        ParamSpace(upper={"kp": 10.0})  # paper k_p1 = 35 lies above it
    with pytest.raises(ValueError, match="upper bound of km1"):
        ParamSpace(lower={"km1": 1.0}, upper={"km1": 0.5})
    with pytest.raises(ValueError, match="unknown gain"):
        ParamSpace(free=["kpp"])
    with pytest.raises(ValueError, match="shape"):
        ParamSpace().to_controller(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"k_swing\[0\]: give both"):
        ParamSpace(SWING, lower={"k_swing[0]": 0.0})
    with pytest.raises(ValueError, match=r"base value k_swing\[1\] = -1.0 lies outside"):
        ParamSpace(SWING, lower={"k_swing": 0.0}, upper={"k_swing": 5.0})
    with pytest.raises(ValueError, match="no entry is left"):
        ParamSpace(SWING, free=["k_swing"], frozen=["k_swing.theta_s", "k_swing[1]"])
    with pytest.raises(TypeError, match="PARAMS"):
        ParamSpace(cranejax.PAPER_GAINS)
    with pytest.raises(TypeError, match="SwingFeedbackController"):
        ParamSpace(SWING).from_controller(PAPER)
