"""One module per table of the paper; `TABLES` lists them in the paper's order."""

from harness.core.registry import Registry
from harness.tables.base import Table

TABLES: Registry[type[Table]] = Registry("table", base=Table, entry_point_group="harness.tables")
TABLES.register("simulation", "harness.tables.simulation:SimulationTable")
TABLES.register("per_task", "harness.tables.per_task:PerTaskTable")
TABLES.register("realworld", "harness.tables.realworld:RealWorldTable")
TABLES.register("replay", "harness.tables.replay:ReplayTable")
TABLES.register("ablation", "harness.tables.ablation:AblationTable")
TABLES.register("gen4d", "harness.tables.metric_grid:Gen4DTable")
TABLES.register("ood_depth", "harness.tables.metric_grid:OODDepthTable")
TABLES.register("hyperparams", "harness.tables.hyperparams:HyperparamsTable")
PAPER_ORDER = ["simulation", "per_task", "realworld", "ablation", "gen4d", "ood_depth", "hyperparams"]
# Tables of our runs that the paper has no counterpart for, rendered after the paper's.
RUN_TABLES = ["replay"]
