"""Predictive safety filters (Wabersich & Zeilinger, CDC 2018; Automatica 2021).

:class:`SafetyFilter` applies the input closest to a proposal (a learned policy, a human, an
aggressive controller) for which a robust tube MPC problem stays feasible: one QP per step
for linear plants (:class:`LinearFilterQP`, rigid or constraint-tightening tube), successive
linearization for nonlinear plants (:class:`ProposalSLMPC` with its subproblem
:class:`ProposalLinearizedQP`, Lipschitz or contraction tube). The proposal is checked by
:func:`check_proposal_law` and :func:`evaluate_proposal`. Theory: docs/theory.md §11.
"""

from robmpc.controllers.safety.filter import SafetyFilter
from robmpc.controllers.safety.linear import LinearFilterQP
from robmpc.controllers.safety.nonlinear import ProposalLinearizedQP, ProposalSLMPC
from robmpc.controllers.safety.proposal import check_proposal_law, evaluate_proposal

__all__ = [
    "LinearFilterQP",
    "ProposalLinearizedQP",
    "ProposalSLMPC",
    "SafetyFilter",
    "check_proposal_law",
    "evaluate_proposal",
]
