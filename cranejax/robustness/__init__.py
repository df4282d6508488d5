"""Batched robustness studies of the crane controllers.

A study is a table of scenarios (one row per scenario, one column per
factor: cargo mass, start, target, knock, sensors, saturation, control
period, friction, parameter mismatch), declared in a TOML config, run for
one or more controllers in fixed-size batches, and summarised as
per-scenario metrics (CSV), statistics (JSON) and figures (PNG).

    from cranejax import robustness as rb
    cfg = rb.load_config("configs/robustness_quick.toml")
    sset = rb.make_scenario_set(cfg)          # reproducible from study.seed
    sset.save("set.npz"); rb.ScenarioSet.load("set.npz") == sset
    summary = rb.run_study(cfg, "out/study")  # resumable: resume=True

Command line: ``cranejax robustness --config FILE.toml --out DIR [--resume]``.
Reference of the config keys: ``docs/robustness.md``.  The factors are the
one scenario vocabulary of cranejax, kept in the core (``cranejax.sim.factors``,
``cranejax.sim.distributions``, re-exported here): tuning's ``[scenarios]``
uses the same names, parser and sampler (``tuning.ScenarioDistribution``).
"""

from typing import TYPE_CHECKING

from cranejax.common import lazy

if TYPE_CHECKING:  # the public names, imported on first use (cranejax.common.lazy)
    from ..common.config import ConfigError
    from ..sim.distributions import MAX_SCENARIOS, Distribution, generate_columns, parse_distribution, parse_factors, table_size
    from ..sim.factors import FACTORS, OLD_NAMES, TABLE_II_RESOLUTION, factors_within, plant_defaults
    from ._config import (
        DEFAULT_CRITERIA,
        METRICS,
        ControllerSpec,
        StudyConfig,
        build_controller,
        load_config,
        parse_config,
    )
    from ._figures import heatmap_table, plot_cdfs, plot_heatmap, plot_swing_envelopes
    from ._runner import (
        StudyError,
        assemble,
        auto_batch_size,
        envelope_times,
        load_results,
        make_scenario_set,
        plan,
        run_study,
        shares_programs,
        switched,
    )
    from ._scenario_set import GroupKey, ScenarioSet, resolution_vector
    from ._summary import batch_metrics, describe, percentile, success

__all__ = [
    "FACTORS", "MAX_SCENARIOS", "OLD_NAMES", "TABLE_II_RESOLUTION", "ConfigError", "Distribution", "generate_columns",
    "parse_distribution", "parse_factors", "table_size", "factors_within", "plant_defaults",
    "METRICS", "DEFAULT_CRITERIA", "StudyConfig", "ControllerSpec", "load_config", "parse_config", "build_controller",
    "ScenarioSet", "GroupKey", "resolution_vector",
    "batch_metrics", "success", "describe", "percentile",
    "StudyError", "make_scenario_set", "run_study", "load_results", "assemble", "plan", "auto_batch_size",
    "envelope_times", "shares_programs", "switched",
    "plot_swing_envelopes", "plot_cdfs", "plot_heatmap", "heatmap_table",
]

__getattr__, __dir__ = lazy.facade(__name__, __file__)
del TYPE_CHECKING, lazy
