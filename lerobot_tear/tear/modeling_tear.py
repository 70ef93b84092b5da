"""TeARAdapter: the telemetry-gated Transformer that rectifies a frozen policy's action at test time.

    state s[B, S] ──► Linear(S, d) ─────────────────────────┐  token 0
    (a_j, T_j, C_j, V_j)[B, A, 4] ──► shared Linear(4, d) ───┤  tokens 1..A
                                          + learned positions┘
        ──► n_layers × pre-LN encoder layer ──► LayerNorm ──► on tokens 1..A:
              gain logit u_j = Linear(d, 1),  residual logit v_j = Linear(d, 1)   (both zero-initialised)
    gate g_j = TelemetryGate(T_j, C_j, V_j)                      (0 in the nominal band, 1 under full stress)
    a_f,j = clip((1 + g_j·γmax·tanh u_j)·a_j + g_j·α·tanh v_j, −1, 1);  a_f,j = a_j bit for bit where g_j = 0.

The parameters keep `nn.TransformerEncoder`'s layout and names, so `TeARReference` (the plain eager oracle in
`eager_reference.py`) loads the same `state_dict`. The forward pass never calls `nn.TransformerEncoder`; it
runs one fused trunk (`_encoder_layer`: `addmm`, `layer_norm`, `scaled_dot_product_attention`, activation)
in two settings:

- training, or any call with autograd on: straight from the parameters;
- eval() with autograd off (`torch.inference_mode()` / `torch.no_grad()`), the deployed path: weights packed
  once into a `_DeployedPath` — linear weights transposed for `addmm`, the state and action projections,
  their biases and the positional embeddings merged into one block matrix so a single `addmm` embeds every
  token, both heads in one matrix — and repacked whenever a parameter changes (optimizer step,
  `load_state_dict`, re-assignment, `.to()`). `compile_for_deployment()` additionally compiles that path
  with TorchInductor (opt-in; see there).

Parameter count for the SO-101 configuration (state_dim=12: 6 joint positions + 6 velocities; action_dim=6
tokens incl. the gripper): 401,154 = token 640 + state 1,664 + positions 896 + 3 × 132,480 encoder layers
+ final LayerNorm 256 + heads 258. The reference code reports ~419 K for its SO-101 adapter (state_dim=29,
5 tokens): 403,202 on the inference path plus a PPO-only value head (16,641) and log_std (5), which TeAR's
supervised recipe never uses and this adapter leaves out. The remaining −2,048 is its larger state
projection (17 × 128 more) against our extra gripper token (+128 positional embedding).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from operator import attrgetter
from pathlib import Path
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor, nn

from lerobot_tear.tear.configuration_tear import TeARConfig
from lerobot_tear.tear.gate import TelemetryGate, faulty_readings

CONFIG_FILENAME = "config.json"
WEIGHTS_FILENAME = "model.safetensors"

_ACTIVATIONS = {"gelu": F.gelu, "relu": F.relu}
_INDUCTOR_CONFIG = {"freezing": True, "max_autotune": True, "cpp_wrapper": True}
"""Inductor settings while `compile_for_deployment` traces and compiles (freezing must be on at trace time,
which per-call `options=` are not): frozen weights let Inductor pick its generated small-matrix GEMM
micro-kernels over MKL, the main cost at batch 1; the C++ wrapper launches the kernels without Python."""
_INDUCTOR_QUIET = {"autotune_num_choices_displayed": 0, "max_autotune_report_choices_stats": False}
"""Autotuning reports Inductor would print to stderr; applied where this torch version has the setting."""

_version_of = attrgetter("_version")


class Rectification(NamedTuple):
    """What one adapter call produced, for callers that log or count as well as act."""

    action: Tensor
    """Corrected action [B, A] in [−1, 1] (equal to the input wherever `gate` is 0)."""
    gate: Tensor
    """Gate g [B, A] actually applied: 0 for pass-through and faulty indices."""
    faulty: Tensor
    """Boolean [B, A]: indices whose telemetry had a NaN or ±inf and therefore passed through."""


class _LayerWeights(NamedTuple):
    """One encoder layer's tensors, linear weights as (in, out) matrices for `addmm`."""

    attn_norm_weight: Tensor
    attn_norm_bias: Tensor
    qkv_weight: Tensor
    qkv_bias: Tensor
    attn_out_weight: Tensor
    attn_out_bias: Tensor
    ffn_norm_weight: Tensor
    ffn_norm_bias: Tensor
    ffn_in_weight: Tensor
    ffn_in_bias: Tensor
    ffn_out_weight: Tensor
    ffn_out_bias: Tensor


class _TrunkWeights(NamedTuple):
    """Everything after the token embedding: encoder layers, final LayerNorm, heads as one (d, 2) matrix."""

    layers: tuple[_LayerWeights, ...]
    final_norm_weight: Tensor
    final_norm_bias: Tensor
    head_weight: Tensor
    head_bias: Tensor


class TeARAdapter(nn.Module):
    """Telemetry-aware action rectifier for any policy whose actions are normalised to [−1, 1].

    Build with `TeARAdapter(state_dim=S, action_dim=A, **overrides)` or `TeARAdapter(config=TeARConfig(...))`.
    Call with state[B, S], action[B, A] and telemetry[B, A, 3] (T in °C, C and V normalised, raw — no
    input normalisation, as in the paper). γmax is `gamma_max_train` in train() mode and `gamma_max_deploy`
    in eval() mode unless `gamma_max=` overrides it.
    """

    def __init__(self, config: TeARConfig | None = None, **fields: Any) -> None:
        super().__init__()
        if config is None:
            config = TeARConfig(**fields)
        elif fields:
            raise ValueError(f"pass either config= or config fields, not both (got {sorted(fields)} too)")
        self.config = config
        # Normal tensors even when built under torch.inference_mode(): their version counters key the
        # deployed path's packed weights.
        with torch.inference_mode(False):
            self._build(config)

    def _build(self, config: TeARConfig) -> None:
        """Parameters (in the reference's layout), gate, buffers, and the deployed-path bookkeeping."""
        declare_network(self, config)
        # Where each parameter lives, read afresh for the packing key so that re-assigned parameters count.
        self._parameter_slots = [
            (module._parameters, name)
            for module in self.modules()
            for name, parameter in module._parameters.items()
            if parameter is not None
        ]
        self._deployment: _Deployment | None = None

    # ------------------------------------------------------------------ public API

    def forward(
        self, state: Tensor, action: Tensor, telemetry: Tensor, *, gamma_max: float | None = None
    ) -> Tensor:
        """Corrected action [B, A]; see `rectify` for the gate and fault mask as well."""
        return self.rectify(state, action, telemetry, gamma_max=gamma_max).action

    def rectify(
        self, state: Tensor, action: Tensor, telemetry: Tensor, *, gamma_max: float | None = None
    ) -> Rectification:
        """Corrected action plus the applied gate and the faulty-telemetry mask, in one pass.

        In train() mode or with autograd on, computed from the live parameters; otherwise by the deployed
        path (packed weights, compiled if `compile_for_deployment()` succeeded for this call's signature).
        """
        self._check_inputs(state, action, telemetry)
        config = self.config
        if gamma_max is None:
            gamma_max = config.gamma_max_train if self.training else config.gamma_max_deploy
        if self.training or torch.is_grad_enabled():
            return self._rectify_live(state, action, telemetry, gamma_max)
        deployment = self._current_deployment()
        if deployment.runs_compiled((state, action, telemetry), gamma_max):
            return deployment.compiled(state, action, telemetry, gamma_max)
        return deployment.path.forward(state, action, telemetry, gamma_max)

    def gate(self, telemetry: Tensor) -> Tensor:
        """Gate g [..., A] that `forward` applies to this telemetry (0 on pass-through and faulty indices)."""
        return self._read_telemetry(telemetry)[0]

    def num_parameters(self) -> int:
        """Number of scalar parameters (the gate has none)."""
        return sum(p.numel() for p in self.parameters())

    def compile_for_deployment(self, batch_size: int = 1) -> bool:
        """Opt-in: compile the deployed path with TorchInductor for one batch size; blocks while it compiles.

        The current weights are frozen into the compiled graph, which lets Inductor replace MKL's small-matrix
        GEMMs (the main cost at batch 1) by generated micro-kernels, and the element-wise work is fused and
        launched from a C++ wrapper. Needs a C++ compiler; takes about a minute on a small CPU the first
        time (autotuning), less once Inductor's on-disk cache is warm. From then on, calls under
        `torch.inference_mode()` with `batch_size` samples and the deployment γmax run compiled; every other
        call, and every call after the weights change, takes the eager deployed path, which computes the
        same. Switches to eval() mode. Returns False, warns and keeps the eager path if compilation fails.
        """
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size={batch_size!r} must be a positive integer")
        self.eval()
        deployment = self._current_deployment()
        with torch.inference_mode(False):  # normal tensors, even if called under inference mode
            example = deployment.path.example_inputs(batch_size)
        try:
            from torch._inductor import config as inductor_config  # heavy: imported only when asked for

            settings = _INDUCTOR_CONFIG | {
                k: v for k, v in _INDUCTOR_QUIET.items() if hasattr(inductor_config, k)
            }
            compiled = torch.compile(deployment.path, dynamic=False)
            with torch.inference_mode(), inductor_config.patch(settings):
                # Inputs made outside and inside inference mode are told apart by the compiled graph's
                # guards: warm up both, so that neither recompiles (slowly, and without these settings).
                for inputs in (example, tuple(x.clone() for x in example)):
                    compiled(*inputs, self.config.gamma_max_deploy)
        except Exception as error:  # any compiler failure: the eager deployed path stays in place
            warnings.warn(
                f"TeAR: compiling the deployed path failed, staying eager ({error!r})", stacklevel=2
            )
            return False
        self._deployment = deployment._replace(compiled=compiled, compiled_batch_size=batch_size)
        return True

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write `config.json` and `model.safetensors` into `directory` (created if needed); return it."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.config.save(directory / CONFIG_FILENAME)
        state = {name: tensor.detach().contiguous().cpu() for name, tensor in self.state_dict().items()}
        save_file(state, directory / WEIGHTS_FILENAME, metadata={"format": "pt"})
        return directory

    @classmethod
    def from_pretrained(
        cls,
        path_or_repo_id: str | Path,
        *,
        state_dim: int | None = None,
        action_dim: int | None = None,
        revision: str | None = None,
    ) -> TeARAdapter:
        """Load a folder written by `save_pretrained`, or a Hugging Face Hub repo id holding one.

        `state_dim` / `action_dim` are what the caller will feed; a checkpoint built for other sizes is
        rejected with a message naming both numbers. The adapter is returned in eval() mode.
        """
        directory = _resolve_checkpoint(path_or_repo_id, revision)
        config = TeARConfig.load(directory / CONFIG_FILENAME)
        for name, provided in (("state_dim", state_dim), ("action_dim", action_dim)):
            expected = getattr(config, name)
            if provided is not None and provided != expected:
                raise ValueError(
                    f"checkpoint {directory} expects {name}={expected} but the robot provides {provided}"
                )
        adapter = cls(config)
        adapter._load_weights(directory / WEIGHTS_FILENAME)
        return adapter.eval()

    def __getstate__(self) -> dict[str, Any]:
        """Pickle or copy without the deployed-path cache (compiled code does not pickle; it is rebuilt)."""
        return {**self.__dict__, "_deployment": None}

    # ------------------------------------------------------------------ internals

    def _read_telemetry(self, telemetry: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        return _read_telemetry(telemetry, *self._telemetry_rules())

    def _telemetry_rules(
        self,
    ) -> tuple[TelemetryGate | None, Tensor, Tensor | None, TelemetryGate | None]:
        """The gate (None: the no-telemetry baseline, always open), the nominal reading for faulty indices,
        the pass-through mask (None: no index), and the gate whose severity coordinates the tokens carry
        (None: the raw reading, `token_telemetry="raw"`)."""
        passthrough = self.passthrough if self.config.passthrough_indices else None
        gate = self.telemetry_gate if self.config.telemetry_inputs else None
        severity = self.telemetry_gate if self.config.token_telemetry == "severity" else None
        return gate, self.nominal_telemetry, passthrough, severity

    def _check_inputs(self, state: Tensor, action: Tensor, telemetry: Tensor) -> None:
        config = self.config
        if action.dim() != 2 or action.shape[1] != config.action_dim:
            raise ValueError(
                f"action must have shape [batch, {config.action_dim}] (action_dim), got {tuple(action.shape)}"
            )
        batch = action.shape[0]
        if state.shape != (batch, config.state_dim):
            raise ValueError(
                f"state must have shape [{batch}, {config.state_dim}] (state_dim), got {tuple(state.shape)}"
            )
        if telemetry.shape != (batch, config.action_dim, 3):
            raise ValueError(
                f"telemetry must have shape [{batch}, {config.action_dim}, 3] (T, C, V per action index), "
                f"got {tuple(telemetry.shape)}"
            )
        dtype = self.nominal_telemetry.dtype
        for name, tensor in (("state", state), ("action", action), ("telemetry", telemetry)):
            if tensor.dtype != dtype:
                raise ValueError(f"{name} is {tensor.dtype} but the adapter's weights are {dtype}")

    def _rectify_live(
        self, state: Tensor, action: Tensor, telemetry: Tensor, gamma_max: float
    ) -> Rectification:
        """Training / autograd path: straight from the parameters, so gradients reach every one of them."""
        gate, faulty, telemetry = self._read_telemetry(telemetry)
        action_tokens = self.token_proj(torch.cat([action.unsqueeze(-1), telemetry], dim=-1))
        tokens = torch.cat([self.state_proj(state).unsqueeze(1), action_tokens], dim=1) + self.pos_emb
        dropout = self.config.dropout if self.training else 0.0
        logits = _logits(tokens, self._trunk_weights(), self.config, dropout)
        return Rectification(_corrected(action, gate, logits, gamma_max, self.config.alpha), gate, faulty)

    def _trunk_weights(self) -> _TrunkWeights:
        """Transposed views of the live parameters (autograd flows through them)."""
        layers = tuple(
            _LayerWeights(
                layer.norm1.weight,
                layer.norm1.bias,
                layer.self_attn.in_proj_weight.t(),
                layer.self_attn.in_proj_bias,
                layer.self_attn.out_proj.weight.t(),
                layer.self_attn.out_proj.bias,
                layer.norm2.weight,
                layer.norm2.bias,
                layer.linear1.weight.t(),
                layer.linear1.bias,
                layer.linear2.weight.t(),
                layer.linear2.bias,
            )
            for layer in self.encoder.layers
        )
        return _TrunkWeights(
            layers=layers,
            final_norm_weight=self.final_norm.weight,
            final_norm_bias=self.final_norm.bias,
            head_weight=torch.cat([self.gain_head.weight, self.residual_head.weight]).t(),
            head_bias=torch.cat([self.gain_head.bias, self.residual_head.bias]),
        )

    def _current_deployment(self) -> _Deployment:
        """The deployed path for the current weights: repacked, any compilation dropped, when they change."""
        parameters = [slots[name] for slots, name in self._parameter_slots]
        if any(map(Tensor.is_inference, parameters)):
            warnings.warn(
                "TeAR: some parameters are inference tensors (moved, copied or assigned under "
                "torch.inference_mode()); changes to those are not tracked, so the deployed path is "
                "repacked on every call. Do that outside inference mode to get the fast path back.",
                stacklevel=3,
            )
            key = None
        else:
            key = (*map(Tensor.data_ptr, parameters), *map(_version_of, parameters))
        if key is None or self._deployment is None or self._deployment.key != key:
            self._deployment = _Deployment(key, parameters, _DeployedPath(self))
        return self._deployment

    def _load_weights(self, path: Path) -> None:
        if not path.is_file():
            raise FileNotFoundError(f"TeAR weights {path} not found")
        try:
            state = load_file(path)
        except (SafetensorError, OSError, ValueError) as error:
            raise ValueError(
                f"TeAR weights {path} are unreadable (truncated or corrupt?): {error}"
            ) from error
        expected = self.state_dict()
        missing = sorted(set(expected) - set(state))
        unexpected = sorted(set(state) - set(expected))
        if missing or unexpected:
            raise ValueError(
                f"TeAR weights {path} do not match the config: missing {missing}, unexpected {unexpected}"
            )
        mismatched = [
            f"{name} has shape {tuple(state[name].shape)}, the config needs {tuple(tensor.shape)}"
            for name, tensor in expected.items()
            if state[name].shape != tensor.shape
        ]
        if mismatched:
            shown = "; ".join(mismatched[:3]) + ("; ..." if len(mismatched) > 3 else "")
            raise ValueError(
                f"TeAR weights {path} do not fit the config ({len(mismatched)} tensors): {shown}"
            )
        self.load_state_dict(state)


def declare_network(module: nn.Module, config: TeARConfig) -> None:
    """Give `module` TeAR's parameters (the reference code's names and initialisation), its gate and its
    buffers. `TeARAdapter` and the eager `TeARReference` share this layout, so each loads the other's
    `state_dict()`; they compute with it independently."""
    d, a = config.d_model, config.action_dim
    module.token_proj = nn.Linear(4, d)
    module.state_proj = nn.Linear(config.state_dim, d)
    module.pos_emb = nn.Parameter(torch.empty(1, a + 1, d))
    nn.init.normal_(module.pos_emb, std=0.02)
    layer = nn.TransformerEncoderLayer(
        d, config.n_heads, config.ffn_dim, config.dropout, config.activation, batch_first=True, norm_first=True
    )
    module.encoder = nn.TransformerEncoder(layer, config.n_layers, enable_nested_tensor=False)
    module.final_norm = nn.LayerNorm(d)
    module.gain_head = nn.Linear(d, 1)
    module.residual_head = nn.Linear(d, 1)
    for head in (module.gain_head, module.residual_head):
        nn.init.zeros_(head.weight)
        nn.init.zeros_(head.bias)
    module.telemetry_gate = TelemetryGate.from_config(config)
    module.register_buffer("nominal_telemetry", torch.tensor(config.nominal_telemetry), persistent=False)
    passthrough = torch.zeros(a, dtype=torch.bool)
    passthrough[list(config.passthrough_indices)] = True
    module.register_buffer("passthrough", passthrough, persistent=False)


class _DeployedPath(nn.Module):
    """The adapter's eval-mode computation on its weights packed for inference (what gets compiled).

    Valid for one version of the weights only: `TeARAdapter._current_deployment` replaces it on any change.
    """

    def __init__(self, adapter: TeARAdapter) -> None:
        super().__init__()
        config = adapter.config
        self.config = config
        self.telemetry_rules = adapter._telemetry_rules()
        with torch.no_grad():
            trunk = adapter._trunk_weights()
            self.trunk = trunk._replace(
                layers=tuple(
                    _LayerWeights(*(t.detach().contiguous() for t in layer)) for layer in trunk.layers
                ),
                final_norm_weight=trunk.final_norm_weight.detach(),
                final_norm_bias=trunk.final_norm_bias.detach(),
                head_weight=trunk.head_weight.contiguous(),
            )
            # Rows [state, a_0..a_{A-1}, T_0, C_0, V_0, T_1, ...] → columns [token 0 | token 1 | ... | A].
            token_weight = adapter.token_proj.weight.t().contiguous()  # rows a, T, C, V
            eye = torch.eye(config.action_dim, dtype=token_weight.dtype, device=token_weight.device)
            action_rows = torch.cat([torch.kron(eye, token_weight[:1]), torch.kron(eye, token_weight[1:])])
            self.embed_weight = torch.block_diag(adapter.state_proj.weight.t(), action_rows)
            biases = torch.cat([adapter.state_proj.bias, adapter.token_proj.bias.repeat(config.action_dim)])
            self.embed_bias = biases + adapter.pos_emb.flatten()

    def forward(self, state: Tensor, action: Tensor, telemetry: Tensor, gamma_max: float) -> Rectification:
        gate, faulty, telemetry = _read_telemetry(telemetry, *self.telemetry_rules)
        features = torch.cat([state, action, telemetry.flatten(1)], dim=1)
        tokens = torch.addmm(self.embed_bias, features, self.embed_weight)
        logits = _logits(tokens, self.trunk, self.config, dropout=0.0)
        return Rectification(_corrected(action, gate, logits, gamma_max, self.config.alpha), gate, faulty)

    def example_inputs(self, batch_size: int) -> tuple[Tensor, Tensor, Tensor]:
        """Inputs of the right shape, dtype and device with every gate open (for compiling)."""
        like = self.embed_weight
        state = like.new_zeros(batch_size, self.config.state_dim)
        action = like.new_zeros(batch_size, self.config.action_dim)
        hot = like.new_tensor([self.config.temperature_corners_c[1], *self.config.nominal_telemetry[1:]])
        return state, action, hot.expand(batch_size, self.config.action_dim, 3).contiguous()


class _Deployment(NamedTuple):
    """The deployed path for one snapshot of the weights, optionally compiled for one batch size."""

    key: tuple[int, ...] | None
    """Storage address and version counter of every parameter when packed (None: not trackable)."""
    parameters: list[nn.Parameter]
    """Those parameters, held so that a replaced one cannot be freed and its address reused in `key`."""
    path: _DeployedPath
    compiled: Callable[..., Rectification] | None = None
    compiled_batch_size: int = 0

    def runs_compiled(self, inputs: tuple[Tensor, ...], gamma_max: float) -> bool:
        """Only the call signature it was compiled for: anything else would make torch.compile recompile."""
        return (
            self.compiled is not None
            and inputs[0].shape[0] == self.compiled_batch_size
            and gamma_max == self.path.config.gamma_max_deploy
            and torch.is_inference_mode_enabled()
            and all(x.is_contiguous() for x in inputs)
        )


def _read_telemetry(
    telemetry: Tensor,
    gate: TelemetryGate | None,
    nominal: Tensor,
    passthrough: Tensor | None,
    severity: TelemetryGate | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """(gate applied [B, A], faulty mask [B, A], telemetry for the tokens, faulty readings made nominal).

    Without a gate (the no-telemetry baseline) the reading is ignored: the gate is open everywhere and every
    token sees the nominal reading. With `severity`, the tokens carry its coordinates of that reading.
    """
    if gate is None:
        faulty = torch.zeros(telemetry.shape[:-1], dtype=torch.bool, device=telemetry.device)
        applied = torch.ones(telemetry.shape[:-1], dtype=telemetry.dtype, device=telemetry.device)
        token_telemetry = nominal.expand_as(telemetry)
    else:
        faulty = faulty_readings(telemetry)
        applied = gate(telemetry, faulty)
        token_telemetry = torch.where(faulty.unsqueeze(-1), nominal, telemetry)
    if severity is not None:
        token_telemetry = severity.coordinates(token_telemetry)
    if passthrough is not None:
        applied = applied.masked_fill(passthrough, 0.0)
    return applied, faulty, token_telemetry


def _logits(tokens: Tensor, weights: _TrunkWeights, config: TeARConfig, dropout: float) -> Tensor:
    """Gain and residual logits [B, A, 2] (before tanh, gate) from tokens [B, A + 1, d] or [B, (A + 1)·d]."""
    batch, d = tokens.shape[0], config.d_model
    x = tokens.reshape(-1, d)
    for layer in weights.layers:
        x = _encoder_layer(x, layer, batch, config, dropout)
    x = x.view(batch, config.action_dim + 1, d)[:, 1:]
    x = torch.layer_norm(x, (d,), weights.final_norm_weight, weights.final_norm_bias).view(-1, d)
    return torch.addmm(weights.head_bias, x, weights.head_weight).view(batch, config.action_dim, 2)


def _encoder_layer(x: Tensor, w: _LayerWeights, batch: int, config: TeARConfig, dropout: float) -> Tensor:
    """One pre-LN layer on the flattened residual stream x[B·L, d], as in `nn.TransformerEncoderLayer`."""
    d, heads = config.d_model, config.n_heads
    h = torch.layer_norm(x, (d,), w.attn_norm_weight, w.attn_norm_bias)
    q, k, v = (
        torch.addmm(w.qkv_bias, h, w.qkv_weight).view(batch, -1, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
    )
    attention = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout).transpose(1, 2).reshape(x.shape)
    x = x + _dropout(torch.addmm(w.attn_out_bias, attention, w.attn_out_weight), dropout)
    h = torch.layer_norm(x, (d,), w.ffn_norm_weight, w.ffn_norm_bias)
    h = _dropout(_ACTIVATIONS[config.activation](torch.addmm(w.ffn_in_bias, h, w.ffn_in_weight)), dropout)
    return x + _dropout(torch.addmm(w.ffn_out_bias, h, w.ffn_out_weight), dropout)


def _corrected(action: Tensor, gate: Tensor, logits: Tensor, gamma_max: float, alpha: float) -> Tensor:
    """a_f = clip((1 + g·γmax·tanh u)·a + g·α·tanh v, −1, 1), and exactly a where g = 0.

    Computed as a + γmax·(g·tanh u)·a + α·(g·tanh v). A NaN logit (from a non-finite state) means "no
    correction", so a finite action never turns into NaN.
    """
    gain, residual = (torch.tanh(logits.nan_to_num(nan=0.0)) * gate.unsqueeze(-1)).unbind(-1)
    corrected = (
        torch.addcmul(action, gain, action, value=gamma_max).add(residual, alpha=alpha).clamp(-1.0, 1.0)
    )
    return torch.where(gate > 0.0, corrected, action)


def _dropout(x: Tensor, p: float) -> Tensor:
    return F.dropout(x, p) if p > 0.0 else x


def _resolve_checkpoint(path_or_repo_id: str | Path, revision: str | None) -> Path:
    """A local checkpoint folder as is, or Hub repo "owner/name" fetched (and cached) by huggingface_hub."""
    path = Path(path_or_repo_id)
    if path.is_dir():
        return path
    repo_id = str(path_or_repo_id)
    if isinstance(path_or_repo_id, Path) or path.exists() or repo_id.count("/") != 1:
        raise FileNotFoundError(f"TeAR checkpoint folder {path} not found")
    from huggingface_hub import snapshot_download

    try:
        snapshot = snapshot_download(
            repo_id=repo_id, revision=revision, allow_patterns=[CONFIG_FILENAME, WEIGHTS_FILENAME]
        )
    except (OSError, ValueError) as error:  # huggingface_hub's HTTP, offline and validation errors
        raise FileNotFoundError(
            f"no TeAR checkpoint folder {path}, and fetching Hub repo {repo_id!r} failed: {error}"
        ) from error
    return Path(snapshot)
