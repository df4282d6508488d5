"""``build_controller``: one way to build a controller from options, used by
``experiments``, the robustness and tuning configs; the law registry."""


import numpy as np
import pytest
from helpers import assert_same_tree

import cranejax as cj
from cranejax.common.config import ConfigError
from cranejax.common.units import RAD_PER_DEG as DEG
from cranejax.control.build import LAWS, register_law


def _same_tree(a, b):
    assert_same_tree(a, b, dtypes=False)


@pytest.fixture(scope="module")
def lqr_default():
    return cj.build_controller("lqr")


# -------------------------------------------------------------------- proposed
def test_proposed_defaults_are_the_papers_law():
    c = cj.build_controller()
    _same_tree(c, cj.AdaptiveController())
    assert c.gains is cj.PAPER_GAINS and c.friction_feedforward is None


def test_proposed_options_are_passed_on():
    c = cj.build_controller("proposed", estimator="integral", filter_init="plant", mcp0=0.3,
                            friction_feedforward=True, l_max=0.9)
    assert (c.estimator, c.filter_init, float(c.mcp0), float(c.l_max)) == ("integral", "plant", 0.3, 0.9)
    assert c.friction_feedforward is cj.PAPER_FRICTION
    own = cj.Friction(f1=np.array([1.0, 2.0, 3.0]), f2=np.array([10.0, 10.0, 10.0]), f3=np.array([0.1, 0.2, 0.3]))
    assert cj.build_controller(friction_feedforward=own).friction_feedforward is own
    assert cj.build_controller(friction_feedforward=False).friction_feedforward is None


def test_gains_from_every_form(tmp_path):
    g = cj.Gains.from_dict({"phi": [30, 40, 30]})
    assert cj.build_controller(gains=g).gains is g
    assert cj.build_controller(gains="paper").gains is cj.PAPER_GAINS
    np.testing.assert_array_equal(cj.build_controller(gains={"phi": [30, 40, 30]}).gains.phi, [30.0, 40.0, 30.0])
    path = tmp_path / "g.json"
    g.save(path)
    np.testing.assert_array_equal(cj.build_controller(gains=path).gains.phi, [30.0, 40.0, 30.0])
    np.testing.assert_array_equal(cj.build_controller(gains=str(path)).gains.kp, cj.PAPER_GAINS.kp)


# ------------------------------------------------------------------------- lqr
def test_lqr_defaults_design_on_the_1kg_plant_about_exp1(lqr_default):
    ref = cj.LQRController.design(cj.CraneParams(m_c=1.0), np.array([45 * DEG, 0.5, 0.5]))
    _same_tree(lqr_default, ref)
    _same_tree(cj.experiments.make_controller("lqr"), lqr_default)


def test_lqr_options():
    c = cj.build_controller("lqr", design_target=(30 * DEG, 0.4, 0.6), nominal_m_c=1.5)
    ref = cj.LQRController.design(cj.CraneParams(m_c=1.5), np.array([30 * DEG, 0.4, 0.6]))
    _same_tree(c, ref)
    assert float(c.m_nominal) == 1.5
    heavy = cj.build_controller("lqr", params=cj.CraneParams(m_c=1.5, m_t=10.0), design_target=(30 * DEG, 0.4, 0.6))
    assert float(heavy.m_nominal) == 1.5 and not np.allclose(np.asarray(heavy.k), np.asarray(c.k))


# ---------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "law,options,message",
    [
        (
            "pid",
            {},
            "law: unknown controller law 'pid'; choose one of ['enhanced_coupling', 'friction_swing', 'lqr', "
            "'proposed', 'scheduled', 'swing_feedback']",
        ),
        ("lqr", {"gains": "paper"}, "gains: not an option of the 'lqr' law; allowed: design_target, params, nominal_m_c"),
        ("proposed", {"design_target": (0, 0, 0.5)}, "design_target: not an option of the 'proposed' law; allowed: gains,"),
        ("proposed", {"gains": 3}, 'gains: expected a Gains, "paper", a mapping of gain fields or a gains JSON path, got 3'),
        ("proposed", {"friction_feedforward": "auto"}, "friction_feedforward: expected true, false or a Friction, got 'auto'"),
        ("lqr", {"design_target": (0.0, 0.5)}, "design_target: expected 3 finite numbers (θsd rad, x_d m, l_d m)"),
        ("proposed", {"estimator": "magic"}, "AdaptiveController.estimator must be one of"),
    ],
)
def test_bad_options(law, options, message):
    with pytest.raises(ValueError) as info:
        cj.build_controller(law, **options)
    assert message in str(info.value)


def test_unknown_law_is_a_config_error():
    with pytest.raises(ConfigError):
        cj.build_controller("fuzzy_logic")


def test_a_new_law_is_one_registry_entry(monkeypatch):
    monkeypatch.setitem(LAWS, "slow", LAWS["proposed"])  # keep the registry as it was after the test
    register_law("slow", lambda gain=1.0: cj.build_controller(gains={"kp": [gain] * 3}), ("gain",))
    c = cj.build_controller("slow", gain=2.0)
    np.testing.assert_array_equal(c.gains.kp, [2.0, 2.0, 2.0])
    with pytest.raises(ConfigError, match="^mcp0: not an option of the 'slow' law; allowed: gain$"):
        cj.build_controller("slow", mcp0=1.0)


# ------------------------------------------------------- the front ends' calls
def test_robustness_build_controller_is_the_builder(tmp_path, lqr_default):
    from cranejax.robustness import build_controller as rb_build
    from cranejax.robustness import parse_config

    (tmp_path / "g.json").write_text('{"phi": [30, 40, 30]}')
    cfg = parse_config({"controllers": {
        "mine": {"type": "proposed", "gains": "g.json", "friction_feedforward": "auto", "mcp0": 1,
                 "estimator": "integral"},
        "lqr": {"type": "lqr"},
        "lqr2": {"type": "lqr", "design_target": [30.0, 0.4, 0.6], "nominal_m_c": 1.5},
    }}, base_dir=str(tmp_path))
    on = rb_build(cfg.controllers["mine"], cfg, friction=True)
    off = rb_build(cfg.controllers["mine"], cfg, friction=False)
    assert on.friction_feedforward is cj.PAPER_FRICTION and off.friction_feedforward is None
    _same_tree(off, cj.build_controller(gains={"phi": [30, 40, 30]}, mcp0=1.0, estimator="integral"))
    _same_tree(rb_build(cfg.controllers["lqr"], cfg, friction=False), lqr_default)
    _same_tree(rb_build(cfg.controllers["lqr2"], cfg, friction=False),
               cj.build_controller("lqr", design_target=(30 * DEG, 0.4, 0.6), nominal_m_c=1.5))


def test_tuning_controller_is_the_builder():
    from tuning import config as cfgmod

    cfg = cfgmod.validate({"controller": {"estimator": "integral", "filter_init": "plant", "mcp0": 0.2,
                                          "init_gains": "paper"}})
    _same_tree(cfgmod.controller(cfg), cj.build_controller(estimator="integral", filter_init="plant", mcp0=0.2))
    g = cj.Gains.from_dict({"phi": [30, 40, 30]})
    assert cfgmod.controller(cfg, g).gains is g
