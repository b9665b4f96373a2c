"""Synthetic demonstrations with ground truth (`lwcpl synth`).

- :mod:`surface`  flat surfaces, the task e of eq. 25, A = ∂e/∂q, the split ts/ns/N
- :mod:`policy`   the true unconstrained policy π = J_ρ⁺κ + N_ργ (eq. 36 form, nonlinear γ)
- :mod:`rollout`  u = A⁺b + Nπ evaluated and integrated, batched over rows
- :mod:`protocol` the paper's Section V protocol in memory (Dataset + Truth)
- :mod:`human`    human-demonstrator logs (100 Hz, approach / contact / retreat)
- :mod:`contact`  the sponge contact wrench
- :mod:`generate` the files ``lwcpl synth`` writes
"""

from lwcpl_cli.synth.human import HumanConfig, simulate_human
from lwcpl_cli.synth.ground_truth_policy import PolicyParams
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, protocol_dataset, simulate_protocol

__all__ = [
    "HumanConfig",
    "PolicyParams",
    "ProtocolConfig",
    "observe",
    "protocol_dataset",
    "simulate_human",
    "simulate_protocol",
]
