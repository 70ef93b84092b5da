"""The adapter's fused paths compute what the plain eager reference computes; packed weights stay fresh."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch

from lerobot_tear.tear.eager_reference import TeARReference
from lerobot_tear.tear.modeling_tear import TeARAdapter

# Emitted by TorchInductor's own imports when the compiled-path tests load it; not about this code.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")

STATE_DIM, ACTION_DIM = 12, 6
TOLERANCE = {"rtol": 0.0, "atol": 1e-5}



def randomise(module: torch.nn.Module, seed: int) -> None:
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.2)


def inputs(batch: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """State, action in [−1, 1], and telemetry from cool to severe (most gates partly open)."""
    generator = torch.Generator().manual_seed(seed)
    state = torch.randn(batch, STATE_DIM, generator=generator)
    action = torch.rand(batch, ACTION_DIM, generator=generator) * 2 - 1
    low, high = torch.tensor([20.0, 0.10, 0.45]), torch.tensor([75.0, 1.05, 1.00])
    return state, action, low + (high - low) * torch.rand(batch, ACTION_DIM, 3, generator=generator)


@pytest.fixture(scope="module")
def pair() -> tuple[TeARAdapter, TeARReference]:
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(5,))
    randomise(adapter, seed=0)
    return adapter, TeARReference.from_adapter(adapter)


def test_the_reference_and_the_adapter_share_one_state_dict(pair):
    adapter, reference = pair
    assert {k: v.shape for k, v in reference.state_dict().items()} == {
        k: v.shape for k, v in adapter.state_dict().items()
    }
    assert sum(p.numel() for p in reference.parameters()) == adapter.num_parameters()


@pytest.mark.parametrize("batch", [1, 2, 7, 64])
def test_deployed_path_matches_the_reference(pair, batch):
    adapter, reference = pair
    adapter.eval()
    reference.eval()
    state, action, telemetry = inputs(batch)
    with torch.inference_mode():
        fast, expected = adapter(state, action, telemetry), reference(state, action, telemetry)
    assert not torch.equal(fast, action)  # the comparison is not vacuous
    torch.testing.assert_close(fast, expected, **TOLERANCE)


def test_the_no_telemetry_adapter_matches_the_reference():
    adapter = TeARAdapter(
        state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(5,), telemetry_inputs=False
    )
    randomise(adapter, seed=1)
    reference = TeARReference.from_adapter(adapter).eval()
    state, action, telemetry = inputs(8)
    telemetry[0] = torch.tensor([25.0, 0.2, 1.0])  # cool: a telemetry-gated adapter would pass it through
    with torch.inference_mode():
        fast, expected = adapter.eval()(state, action, telemetry), reference(state, action, telemetry)
    assert not torch.equal(fast[0, :5], action[0, :5]) and torch.equal(fast[:, 5], action[:, 5])
    torch.testing.assert_close(fast, expected, **TOLERANCE)


@pytest.mark.parametrize("mode", ["train", "inference"])
def test_faults_and_pass_through_match_the_reference(pair, mode):
    adapter, reference = pair
    state, action, telemetry = inputs(4, seed=9)
    telemetry[0, 1, 0] = float("nan")
    telemetry[1, 3, 2] = float("-inf")
    telemetry[2, 0, 1] = float("inf")
    state[3, 4] = float("nan")  # the whole sample passes through
    with torch.inference_mode(mode == "inference"):
        fast = adapter.train(mode == "train")(state, action, telemetry)
        expected = reference.train(mode == "train")(state, action, telemetry)
    torch.testing.assert_close(fast, expected, **TOLERANCE)
    assert torch.equal(fast[3], action[3])
    assert fast[0, 1] == action[0, 1] and fast[1, 3] == action[1, 3] and fast[2, 0] == action[2, 0]
    assert fast[:, 5].tolist() == action[:, 5].tolist()  # the pair's passthrough index


@pytest.mark.parametrize("grad", [False, True], ids=["no_grad", "grad"])
def test_eval_mode_outside_inference_mode_matches_the_reference(pair, grad):
    adapter, reference = pair
    adapter.eval()
    reference.eval()
    with torch.set_grad_enabled(grad):
        fast, expected = adapter(*inputs(16)), reference(*inputs(16))
    torch.testing.assert_close(fast, expected, **TOLERANCE)


@pytest.mark.parametrize("batch", [1, 32])
def test_training_path_matches_the_reference_in_values_and_gradients(pair, batch):
    adapter, reference = pair
    adapter.train()
    reference.train()
    state, action, telemetry = inputs(batch, seed=1)
    target = torch.rand(batch, ACTION_DIM) * 2 - 1
    outputs = []
    for model in (adapter, reference):
        model.zero_grad()
        output = model(state, action, telemetry)
        (output - target).abs().mean().backward()
        outputs.append(output.detach())
    torch.testing.assert_close(outputs[0], outputs[1], **TOLERANCE)
    reference_grads = dict(reference.named_parameters())
    for name, parameter in adapter.named_parameters():
        torch.testing.assert_close(parameter.grad, reference_grads[name].grad, rtol=1e-4, atol=1e-6, msg=name)


def packed_snapshot(adapter: TeARAdapter) -> object:
    """The adapter's cached deployed path (private: the cache itself is what these tests are about)."""
    return adapter._deployment.path


def deployed(adapter: TeARAdapter, batch_inputs) -> torch.Tensor:
    with torch.inference_mode():
        return adapter.eval()(*batch_inputs)


def test_weights_are_packed_once_and_repacked_after_an_optimizer_step():
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM)
    randomise(adapter, seed=2)
    batch_inputs = inputs(4, seed=2)
    before = deployed(adapter, batch_inputs)
    snapshot = packed_snapshot(adapter)
    assert torch.equal(deployed(adapter, batch_inputs), before)
    assert packed_snapshot(adapter) is snapshot

    optimizer = torch.optim.AdamW(adapter.parameters(), lr=1e-2)
    adapter.train()
    adapter(*batch_inputs).sum().backward()
    optimizer.step()

    after = deployed(adapter, batch_inputs)
    assert packed_snapshot(adapter) is not snapshot
    assert not torch.allclose(after, before)
    with torch.inference_mode():
        expected = TeARReference.from_adapter(adapter).eval()(*batch_inputs)
    torch.testing.assert_close(after, expected, **TOLERANCE)


def test_load_state_dict_refreshes_the_packed_weights():
    adapter, donor = (TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM) for _ in range(2))
    randomise(adapter, seed=3)
    randomise(donor, seed=4)
    batch_inputs = inputs(4, seed=3)
    before = deployed(adapter, batch_inputs)
    adapter.load_state_dict(donor.state_dict())
    after = deployed(adapter, batch_inputs)
    assert not torch.allclose(after, before)
    assert torch.equal(after, deployed(donor, batch_inputs))


def test_reassigned_and_converted_parameters_refresh_the_packed_weights():
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM)
    randomise(adapter, seed=5)
    batch_inputs = inputs(4, seed=5)
    before = deployed(adapter, batch_inputs)
    adapter.residual_head.bias = torch.nn.Parameter(torch.tensor([3.0]))
    reassigned = deployed(adapter, batch_inputs)
    assert not torch.allclose(reassigned, before)

    adapter.double()
    doubled = deployed(adapter, tuple(x.double() for x in batch_inputs))
    assert doubled.dtype == torch.float64
    torch.testing.assert_close(doubled.float(), reassigned, **TOLERANCE)


def test_an_adapter_built_under_inference_mode_still_notices_new_weights():
    donor = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM)
    randomise(donor, seed=10)
    batch_inputs = inputs(2, seed=10)
    with torch.inference_mode():
        adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM).eval()
        before = adapter(*batch_inputs)
        adapter.load_state_dict(donor.state_dict())
        after = adapter(*batch_inputs)
    assert not torch.allclose(after, before)
    assert torch.equal(after, deployed(donor, batch_inputs))


@pytest.mark.parametrize("conversion", ["deepcopy", "double"])
def test_inference_tensor_parameters_are_repacked_on_every_call(pair, conversion):
    """Made under inference mode, parameters are inference tensors: no version counter to watch."""
    adapter, reference = pair
    with torch.inference_mode():
        adapter = copy.deepcopy(adapter) if conversion == "deepcopy" else copy.deepcopy(adapter).double()
    reference = reference if conversion == "deepcopy" else copy.deepcopy(reference).double()
    dtype = torch.float64 if conversion == "double" else torch.float32
    batch_inputs = tuple(x.to(dtype) for x in inputs(2, seed=11))
    with pytest.warns(UserWarning, match="inference tensors .* repacked on every call"):
        first = deployed(adapter, batch_inputs)
    with torch.inference_mode(), torch.no_grad():
        adapter.residual_head.bias.add_(1.0)  # an in-place change no version counter records
    with pytest.warns(UserWarning, match="repacked on every call"):
        second = deployed(adapter, batch_inputs)
    torch.testing.assert_close(first, deployed(reference, batch_inputs), **TOLERANCE)
    assert not torch.allclose(second, first)


def test_a_deep_copy_is_independent_of_the_original(pair):
    adapter, reference = pair
    batch_inputs = inputs(3, seed=8)
    deployed(adapter, batch_inputs)  # populate the original's deployed-path cache
    duplicate = copy.deepcopy(adapter)
    with torch.no_grad():
        duplicate.residual_head.bias.fill_(5.0)
    torch.testing.assert_close(
        deployed(adapter, batch_inputs), deployed(reference, batch_inputs), **TOLERANCE
    )
    assert not torch.allclose(deployed(duplicate, batch_inputs), deployed(adapter, batch_inputs))


@pytest.mark.slow
def test_compiled_deployment_matches_the_reference_until_the_weights_change():
    """Compiles with TorchInductor (tens of seconds on a small CPU, cached on disk afterwards)."""
    adapter = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(5,))
    randomise(adapter, seed=6)
    assert adapter.compile_for_deployment(batch_size=1)
    reference = TeARReference.from_adapter(adapter).eval()
    made_outside = inputs(1, seed=99)
    with torch.inference_mode(), torch._dynamo.config.patch(error_on_recompile=True):
        # Inputs made outside or inside inference mode, contiguous: both run compiled without recompiling.
        torch.testing.assert_close(adapter(*made_outside), reference(*made_outside), **TOLERANCE)
        for seed in range(20):
            state, action, telemetry = inputs(1, seed=seed)
            torch.testing.assert_close(
                adapter(state, action, telemetry), reference(state, action, telemetry), **TOLERANCE
            )
            nominal = torch.tensor(adapter.config.nominal_telemetry).expand_as(telemetry).contiguous()
            assert torch.equal(adapter(state, action, nominal).view(torch.int32), action.view(torch.int32))
        # Other batch sizes take the eager deployed path, which computes the same.
        torch.testing.assert_close(adapter(*inputs(3)), reference(*inputs(3)), **TOLERANCE)

    donor = TeARAdapter(state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(5,))
    randomise(donor, seed=7)
    adapter.load_state_dict(donor.state_dict())
    with torch.inference_mode():
        torch.testing.assert_close(
            adapter(*inputs(1)), TeARReference.from_adapter(donor).eval()(*inputs(1)), **TOLERANCE
        )
    assert adapter._deployment.compiled is None  # frozen weights went stale: the eager path took over


def test_compilation_needs_a_positive_batch_size(pair):
    with pytest.raises(ValueError, match="batch_size=0 must be a positive integer"):
        pair[0].compile_for_deployment(batch_size=0)


def test_a_failed_compilation_keeps_the_eager_deployed_path(pair, monkeypatch):
    adapter, reference = pair

    def broken_compile(*args, **kwargs):
        def fail(*call_args):
            raise RuntimeError("no C++ compiler")

        return fail

    monkeypatch.setattr(torch, "compile", broken_compile)
    with pytest.warns(
        UserWarning, match="compiling the deployed path failed, staying eager.*no C\\+\\+ compiler"
    ):
        assert not adapter.compile_for_deployment()
    with torch.inference_mode():
        torch.testing.assert_close(adapter(*inputs(1)), reference.eval()(*inputs(1)), **TOLERANCE)


def test_an_adapter_with_severity_tokens_matches_the_reference_in_training_and_deployment():
    adapter = TeARAdapter(
        state_dim=STATE_DIM, action_dim=ACTION_DIM, passthrough_indices=(5,), token_telemetry="severity"
    )
    randomise(adapter, seed=3)
    reference = TeARReference.from_adapter(adapter)
    state, action, telemetry = inputs(16)
    raw = TeARAdapter(config=dataclasses.replace(adapter.config, token_telemetry="raw"))
    raw.load_state_dict(adapter.state_dict())
    for mode in ("train", "eval"):
        for module in (adapter, reference, raw):
            module.train(mode == "train")
        with torch.no_grad():
            output = adapter(state, action, telemetry)
            torch.testing.assert_close(output, reference(state, action, telemetry), **TOLERANCE)
            assert not torch.allclose(output, raw(state, action, telemetry))  # the tokens do differ
