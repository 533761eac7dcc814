"""Multi-stage (scenario-tree) robust MPC (docs/theory.md §8).

Public names
------------
:class:`MultiStageMPC` (Lucia, Finkler & Engell 2013; Scokaert & Mayne 1998), its scenario
tree :class:`ScenarioTree` (:func:`scenario_tree`), the tree QP :class:`TreeQP` and the tree
SQP :func:`tree_sqp` with its :class:`TreeSQPResult`.
"""

from robmpc.controllers.multistage.controller import MultiStageMPC
from robmpc.controllers.multistage.sqp import TreeSQPResult, tree_sqp
from robmpc.controllers.multistage.transcription import TreeQP
from robmpc.controllers.multistage.tree import ScenarioTree, scenario_tree

__all__ = [
    "MultiStageMPC",
    "ScenarioTree",
    "TreeQP",
    "TreeSQPResult",
    "scenario_tree",
    "tree_sqp",
]
