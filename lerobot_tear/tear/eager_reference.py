"""The TeAR adapter written the plain way, as the paper's reference code does: the correctness oracle.

`TeARReference` builds the same network as `TeARAdapter` from stock modules (`nn.TransformerEncoder` with
`norm_first=True`, `nn.Linear`, `nn.LayerNorm`) and applies the correction formula literally. Its parameter
names and shapes are identical to the adapter's, so either loads the other's `state_dict()`. Tests compare
the fast path against it; `benchmarks/bench_adapter.py` uses it as the baseline. It is not meant for
deployment.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from lerobot_tear.tear.configuration_tear import TeARConfig
from lerobot_tear.tear.gate import faulty_readings
from lerobot_tear.tear.modeling_tear import TeARAdapter, declare_network


class TeARReference(nn.Module):
    """forward(state[B, S], action[B, A], telemetry[B, A, 3]) -> corrected action[B, A]."""

    def __init__(self, config: TeARConfig) -> None:
        super().__init__()
        self.config = config
        declare_network(self, config)  # same parameters and buffers as the adapter; forward below is its own

    @classmethod
    def from_adapter(cls, adapter: TeARAdapter) -> TeARReference:
        """A reference with a copy of `adapter`'s config, weights and train/eval mode."""
        reference = cls(adapter.config)
        reference.load_state_dict(adapter.state_dict())
        return reference.train(adapter.training)

    def forward(
        self, state: Tensor, action: Tensor, telemetry: Tensor, gamma_max: float | None = None
    ) -> Tensor:
        config = self.config
        if gamma_max is None:
            gamma_max = config.gamma_max_train if self.training else config.gamma_max_deploy
        if config.telemetry_inputs:
            faulty = faulty_readings(telemetry)
            gate = self.telemetry_gate(telemetry, faulty)
            telemetry = torch.where(faulty.unsqueeze(-1), self.nominal_telemetry, telemetry)
        else:  # the no-telemetry baseline: always open, every token sees the nominal reading
            gate = torch.ones_like(action)
            telemetry = self.nominal_telemetry.expand_as(telemetry)
        gate = gate.masked_fill(self.passthrough, 0.0)
        if config.token_telemetry == "severity":
            telemetry = self.telemetry_gate.coordinates(telemetry)

        action_tokens = self.token_proj(torch.cat([action.unsqueeze(-1), telemetry], dim=-1))
        state_token = self.state_proj(state).unsqueeze(1)
        tokens = torch.cat([state_token, action_tokens], dim=1) + self.pos_emb
        hidden = self.final_norm(self.encoder(tokens))[:, 1:]

        # A NaN logit (non-finite state) means "no correction", as in the adapter.
        gain_logit = self.gain_head(hidden).squeeze(-1).nan_to_num(nan=0.0)
        residual_logit = self.residual_head(hidden).squeeze(-1).nan_to_num(nan=0.0)
        gain = 1.0 + gate * gamma_max * torch.tanh(gain_logit)
        residual = gate * config.alpha * torch.tanh(residual_logit)
        corrected = (gain * action + residual).clamp(-1.0, 1.0)
        return torch.where(gate > 0.0, corrected, action)
