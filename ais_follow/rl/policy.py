"""A trained actor stored as weights plus a JSON description, and run in plain numpy.

``policy.safetensors`` holds the actor's layers (``layers.{i}.weight``, ``layers.{i}.bias``);
``policy.json`` holds the network shape, activations, the observation scales and the action
mapping. Loading never unpickles anything, and needs neither torch nor stable-baselines3.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import warnings
from dataclasses import dataclass, fields, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.atomic import atomic_path, scratch_folder, write_json_atomic
from ais_follow.errors import AisFollowWarning, ConfigError
from ais_follow.sim.dynamics import COAST_LEADER_FLOOR_MS
from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.simulator import (
    CoastGuard,
    EnvConfig,
    check_cut_rate_limit,
    check_leader_filter_step,
    coast_guard_cap_w,
    rate_limited_power_w,
)

FORMAT = "aisfollow-policy-v1"


@dataclass(frozen=True)
class NumpyActor:
    """A feed-forward actor: ReLU hidden layers, tanh output mapped to the action range.

    Parameters
    ----------
    weights, biases
        Per layer, ``(out, in)`` and ``(out,)`` float arrays.
    action_low, action_high
        The action range the tanh output ``[-1, 1]`` is mapped to.
    meta
        The rest of ``policy.json`` (training provenance).
    observation
        The observations the actor takes (from ``policy.json``; ``None`` for an actor taken
        from a model in memory, whose environment defines them).
    power_rate_limit_w_s
        Largest change of engine power per second the actor was trained with, W/s (0: none;
        :attr:`ais_follow.sim.simulator.EnvConfig.power_rate_limit_w_s`): part of the
        policy, applied by :meth:`bounded_power_w` wherever it drives a vessel.
    control_dt_s
        The step the actor was trained at, s (the bound per call is
        ``power_rate_limit_w_s * control_dt_s``).
    power_cut_rate_limit_w_s
        Largest decrease of engine power per second, W/s, where the actor was trained with a
        faster cut than rise (0: ``power_rate_limit_w_s``;
        :attr:`ais_follow.sim.simulator.EnvConfig.power_cut_rate_limit_w_s`).
    coast_guard
        The analytic cap on the power the actor was trained behind (``None``: none;
        :attr:`ais_follow.sim.simulator.EnvConfig.coast_guard`), applied by
        :meth:`guard_cap_w` before the rate bound (:meth:`bounded_power_w`).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    action_low: float = 0.0
    action_high: float = 1.0
    meta: dict[str, Any] | None = None
    observation: ObservationSpec | None = None
    power_rate_limit_w_s: float = 0.0
    control_dt_s: float = 1.0
    power_cut_rate_limit_w_s: float = 0.0
    coast_guard: CoastGuard | None = None

    def __post_init__(self) -> None:
        check_network(self.weights, self.biases)
        low, high = self.action_low, self.action_high
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ConfigError(f"action range must be finite with low < high, got [{low}, {high}]")
        limit, dt = self.power_rate_limit_w_s, self.control_dt_s
        if not (math.isfinite(limit) and limit >= 0 and math.isfinite(dt) and dt > 0):
            raise ConfigError(
                "the action's power_rate_limit_w_s must be finite and >= 0 and its dt_s "
                f"positive, got {limit} and {dt}"
            )
        check_cut_rate_limit(limit, self.power_cut_rate_limit_w_s)
        if self.coast_guard is not None:
            check_leader_filter_step(self.coast_guard.leader_decel_filter_s, dt)

    def with_environment(self, env: EnvConfig) -> NumpyActor:
        """The actor with the action bound of the environment it was trained in."""
        return replace(
            self,
            power_rate_limit_w_s=env.power_rate_limit_w_s,
            control_dt_s=env.dt_s,
            power_cut_rate_limit_w_s=env.power_cut_rate_limit_w_s,
            coast_guard=env.coast_guard_params(),
        )

    def guard_cap_w(self, state: FollowerState) -> np.ndarray:
        """The most power the policy's coast guard allows each follower now, W.

        :func:`ais_follow.sim.simulator.coast_guard_cap_w`; ``inf`` for every follower of a
        policy without a guard.

        Parameters
        ----------
        state
            What the followers sense now.
        """
        if self.coast_guard is None:
            return np.full(np.shape(state.speed_ms), np.inf)
        return np.asarray(coast_guard_cap_w(self.coast_guard, state), float)

    def bounded_power_w(self, power_w: np.ndarray, previous_power_w: np.ndarray) -> np.ndarray:
        """The engine power the policy applies, W: ``power_w`` within its rate bound.

        Parameters
        ----------
        power_w
            The power the actor's action asks for, W.
        previous_power_w
            The vessel's power in the step before, W.
        """
        return rate_limited_power_w(
            power_w,
            previous_power_w,
            self.power_rate_limit_w_s,
            self.control_dt_s,
            self.power_cut_rate_limit_w_s,
        )

    @property
    def input_size(self) -> int:
        """Number of observations the first layer takes."""
        return int(self.weights[0].shape[1])

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """Actions for observations, ``(n, input_size) -> (n,)`` (or ``(input_size,) -> ()``).

        Computes in the namespace of ``observation`` (numpy, or JAX inside a compiled rollout).
        """
        xp = namespace(observation)
        x = xp.asarray(observation, xp.float64)
        single = x.ndim == 1
        h = xp.atleast_2d(x)
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = _affine(xp, h, w, b)
            h = xp.maximum(h, 0.0) if k < len(self.weights) - 1 else xp.tanh(h)
        action = self.action_low + (h[:, 0] + 1.0) / 2.0 * (self.action_high - self.action_low)
        return action[0] if single else action


def _affine(xp: ModuleType, h: Any, weight: np.ndarray, bias: np.ndarray) -> Any:
    """One layer's ``h W^T + b`` for a batch of rows ``h``.

    Under numpy by :func:`numpy.einsum` (not BLAS): its sum over each row's inputs runs in
    one order whatever the batch, so a row's action does not depend on the rows beside it
    (BLAS picks its kernel by the batch's size, and a follower's action then changed in
    its last bit with the number of episodes or variants run beside it, its trajectory by
    about 1e-7 over a run). Under JAX, inside a compiled rollout, a matrix product.
    """
    if xp is np:
        return np.einsum("nk,jk->nj", h, weight) + bias
    return h @ xp.asarray(weight).T + xp.asarray(bias)


def check_network(weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...]) -> None:
    """Refuse a network that is not one chain of finite layers ending in one action.

    Parameters
    ----------
    weights, biases
        Per layer, ``(out, in)`` and ``(out,)`` arrays.

    Raises
    ------
    ConfigError
        Naming the layer and what is wrong (count, shape, chain, last width, non-finite).
    """
    if not weights or len(weights) != len(biases):
        raise ConfigError(f"{len(weights)} weight and {len(biases)} bias arrays: need equal, >= 1")
    for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
        if np.ndim(w) != 2 or np.ndim(b) != 1 or b.shape[0] != w.shape[0]:
            raise ConfigError(
                f"layer {k}: weight {list(np.shape(w))} and bias {list(np.shape(b))} do not fit "
                "(need (out, in) and (out,))"
            )
        if k and w.shape[1] != weights[k - 1].shape[0]:
            raise ConfigError(
                f"layer {k} takes {w.shape[1]} inputs, "
                f"layer {k - 1} gives {weights[k - 1].shape[0]}"
            )
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise ConfigError(f"layer {k} holds non-finite weights (NaN or inf)")
    if weights[-1].shape[0] != 1:
        raise ConfigError(f"the last layer gives {weights[-1].shape[0]} outputs; the action is 1")


def save_policy(
    folder: str | Path, actor: NumpyActor, observation: ObservationSpec, meta: dict[str, Any]
) -> None:
    """Write ``policy.safetensors`` and ``policy.json`` into ``folder`` (atomically).

    Parameters
    ----------
    folder
        The policy (run) folder.
    actor
        The weights.
    observation
        What the actor observes (stored in ``policy.json``, so the folder describes itself).
    meta
        Provenance: reward, training settings, evaluation.
    """
    from safetensors.numpy import save_file

    if observation.size != actor.input_size:
        raise ConfigError(
            f"the actor takes {actor.input_size} inputs, the observation has {observation.size}"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {}
    for k, (w, b) in enumerate(zip(actor.weights, actor.biases, strict=True)):
        tensors[f"layers.{k}.weight"] = np.ascontiguousarray(w, np.float32)
        tensors[f"layers.{k}.bias"] = np.ascontiguousarray(b, np.float32)
    with atomic_path(folder / "policy.safetensors") as tmp:
        save_file(tensors, str(tmp))
    description = {
        "format": FORMAT,
        "layers": [list(w.shape) for w in actor.weights],
        "hidden_activation": "relu",
        "output_activation": "tanh",
        "action": {
            "low": actor.action_low,
            "high": actor.action_high,
            "meaning": "P / P_max",
            "power_rate_limit_w_s": actor.power_rate_limit_w_s,
            "dt_s": actor.control_dt_s,
            "power_cut_rate_limit_w_s": actor.power_cut_rate_limit_w_s,
            **(
                {"coast_guard": actor.coast_guard.to_json()}
                if actor.coast_guard is not None
                else {}
            ),
        },
        "observation": observation.to_json(),
        **meta,
    }
    write_json_atomic(folder / "policy.json", description)


def copy_with_guard(policy: str | Path, folder: str | Path, **changes: Any) -> CoastGuard:
    """Copy a policy folder with its coast guard's settings changed, and return the new guard.

    The copy holds everything ``policy`` holds; only ``policy.json``'s ``action.coast_guard``
    differs: the policy's guard with ``changes`` (:class:`~ais_follow.sim.simulator.CoastGuard`
    fields, validated as the guard validates them; ``None`` turns an optional part off, as
    ``max_squat_m=None, squat_time_s=None``) written as :func:`save_policy` writes it. The copy
    is built and loaded back in a scratch folder beside ``folder``, then renamed into place
    (replacing a ``folder`` there), so ``folder`` is never half-written. For experiments: the
    actor was trained behind its own guard, and behind another it is a different policy.

    Parameters
    ----------
    policy
        The policy folder (``policy.safetensors`` + ``policy.json``) with a coast guard.
    folder
        Where the copy goes.
    **changes
        The guard's new settings, e.g. ``time_gap_s=42.5`` (s) or ``min_gap_m=100.0`` (m).

    Examples
    --------
    >>> copy_with_guard("models/p", "runs/p_t425", time_gap_s=42.5)  # doctest: +SKIP
    """
    source, destination = Path(policy), Path(folder)
    guard = load_policy(source).coast_guard
    if guard is None:
        raise ConfigError(f"{source / 'policy.json'}: the policy has no coast guard to change")
    settable = {f.name for f in fields(CoastGuard)} - {"vessel"}
    unknown = sorted(set(changes) - settable)
    if unknown:
        raise ConfigError(
            f"not settings of the coast guard: {', '.join(unknown)}"
            f" (it has {', '.join(sorted(settable))})"
        )
    guard = replace(guard, **changes)
    destination.parent.mkdir(parents=True, exist_ok=True)
    scratch = scratch_folder(destination.parent, "policy-copy")
    try:
        staged = scratch / "policy"
        shutil.copytree(source, staged)
        description = json.loads((staged / "policy.json").read_text(encoding="utf-8"))
        description["action"]["coast_guard"] = guard.to_json()
        write_json_atomic(staged / "policy.json", description)
        if load_policy(staged).coast_guard != guard:
            raise ConfigError(f"{staged}: the changed guard does not read back as written")
        if destination.exists():
            os.replace(destination, scratch / "replaced")
        os.replace(staged, destination)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return guard


def training_unfinished(folder: str | Path) -> bool:
    """Whether ``folder`` is a training run's seed folder whose training has not ended.

    Training writes ``progress.csv`` and the best policy so far at every evaluation, and
    ``summary.json`` once it ends; a folder with the first and not the last is still
    training, or was stopped before its end (``train --resume`` finishes it).
    """
    folder = Path(folder)
    return (folder / "progress.csv").exists() and not (folder / "summary.json").exists()


def _warn_if_unfinished(folder: Path) -> None:
    if training_unfinished(folder):
        warnings.warn(
            AisFollowWarning(
                f"{folder}: training has not ended here (progress.csv without summary.json):"
                " the policy is the best so far, and training may still replace it"
            ),
            stacklevel=3,
        )


def load_policy(folder: str | Path) -> NumpyActor:
    """Load a policy folder (``policy.safetensors`` + ``policy.json``) as a numpy actor.

    Warns (:class:`~ais_follow.errors.AisFollowWarning`) when the folder is a run whose
    training has not ended (:func:`training_unfinished`): its policy is the best so far.
    """
    from safetensors.numpy import load_file

    folder = Path(folder)
    _warn_if_unfinished(folder)
    try:
        description = json.loads((folder / "policy.json").read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{folder / 'policy.json'}: cannot read: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{folder / 'policy.json'}: not valid JSON: {exc}") from exc
    if not isinstance(description, dict) or description.get("format") != FORMAT:
        raise ConfigError(f"{folder / 'policy.json'}: not an {FORMAT} file")
    try:
        tensors = load_file(str(folder / "policy.safetensors"))
    except Exception as exc:
        raise ConfigError(f"{folder / 'policy.safetensors'}: cannot read weights: {exc}") from exc
    layers = description.get("layers")
    if not isinstance(layers, list) or not all(
        isinstance(s, list) and len(s) == 2 and all(type(n) is int and n > 0 for n in s)
        for s in layers
    ):
        raise ConfigError(f"{folder / 'policy.json'}: 'layers' must list [out, in] sizes")
    n_layers = len(layers)
    expected = {f"layers.{k}.{part}" for k in range(n_layers) for part in ("weight", "bias")}
    if set(tensors) != expected:
        raise ConfigError(
            f"{folder}: policy.json lists {n_layers} layer(s), the weights file holds "
            f"{sorted(tensors)}"
        )
    weights = tuple(tensors[f"layers.{k}.weight"].astype(np.float64) for k in range(n_layers))
    biases = tuple(tensors[f"layers.{k}.bias"].astype(np.float64) for k in range(n_layers))
    for k, (w, shape) in enumerate(zip(weights, layers, strict=True)):
        if list(w.shape) != shape:
            raise ConfigError(
                f"{folder}: layer {k} has shape {list(w.shape)}, policy.json says {shape}"
            )
    try:
        check_network(weights, biases)
    except ConfigError as exc:
        raise ConfigError(f"{folder / 'policy.safetensors'}: {exc}") from exc
    spec = ObservationSpec.from_json(description.get("observation"), str(folder / "policy.json"))
    if spec.size != weights[0].shape[1]:
        raise ConfigError(
            f"{folder / 'policy.json'}: the observation lists {spec.size} inputs "
            f"({', '.join(spec.names)}), the first layer takes {weights[0].shape[1]}"
        )
    action = description.get("action", {})
    try:
        return NumpyActor(
            weights,
            biases,
            float(action.get("low", 0.0)),
            float(action.get("high", 1.0)),
            description,
            spec,
            float(action.get("power_rate_limit_w_s", 0.0)),
            float(action.get("dt_s", 1.0)),
            float(action.get("power_cut_rate_limit_w_s", 0.0)),
            CoastGuard.from_json(action["coast_guard"]) if "coast_guard" in action else None,
        )
    except (ConfigError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{folder / 'policy.json'}: {exc}") from exc


def coast_guard_doc_string(guard: CoastGuard) -> str:
    """The coast guard in words, for the ONNX model's doc string (apply it outside the model).

    Parameters
    ----------
    guard
        The policy's coast guard.
    """
    text = (
        " Before that, the power asked for is capped at 0 W where the gap left after"
        f" cutting at {guard.cut_rate_w_s:g} W/s and coasting behind a leader holding its"
        f" speed is {guard.min_gap_m:g} m or less, rising linearly to P_max over"
        f" {guard.band_m:g} m above (aisfollow's coast guard; apply outside the model)."
    )
    if guard.hold_speed_ms is not None:
        text += (
            " The cap is never below the power that accelerates the follower by its"
            f" shortfall below min({guard.hold_speed_ms:g} m/s, the leader's speed) over"
            f" ground over {guard.hold_time_s:g} s (the guard's hold)."
        )
    if guard.time_gap_s > 0:
        text += (
            f" The guard's {guard.min_gap_m:g} m grow by {guard.time_gap_s:g} s times the"
            " follower's speed over ground (its time headway)."
        )
    if guard.leader_slowdown_ms > 0:
        text += (
            f" The leader is taken {guard.leader_slowdown_ms:g} m/s slower over ground"
            f" than it is (not below {COAST_LEADER_FLOOR_MS:g} m/s through the water; the"
            " guard's slowdown)."
        )
    if guard.filters_leader:
        text += (
            f" With a filter: the slowdown is the leader's acceleration low-pass filtered"
            f" over {guard.leader_decel_filter_s:g} s (negated) times"
            f" {guard.leader_decel_horizon_s:g} s, within 0 and"
            f" {guard.leader_slowdown_ms:g} m/s."
        )
    if guard.leader_coast_floor_ms > 0:
        text += (
            " The leader is taken to cut its power when the follower does and to coast like"
            f" the follower down to {guard.leader_coast_floor_ms:g} m/s through the water"
            " (the guard's coast floor)."
        )
        if guard.leader_coast_ramp_share != 1.0:
            text += (
                f" The leader holds its speed over the first"
                f" {1.0 - guard.leader_coast_ramp_share:g} of the follower's cut and coasts"
                " over the rest (the guard's ramp share)."
            )
    if guard.fixed_point_cap:
        text += (
            " The cap is at most its fixed point: the largest power whose own guard gap,"
            " taken at that power, lies as far into the band."
        )
    if guard.max_squat_m is not None:
        text += (
            " The cap is at most the power that sheds the follower's speed through the water"
            f" above the speed of a {guard.max_squat_m:g} m Barrass squat over"
            f" {guard.squat_time_s:g} s (the guard's squat cap; hold or not)."
        )
    if guard.squat_stream_share > 0:
        text += (
            f" The squat cap takes {guard.squat_stream_share:g} of a stream running with the"
            " follower as gone."
        )
    if guard.squat_stream_fall_ms > 0:
        text += (
            f" The squat cap allows for the stream falling by {guard.squat_stream_fall_ms:g} m/s"
            " at once."
        )
    return text


def export_onnx(actor: NumpyActor, path: str | Path) -> None:
    """Write the actor as an ONNX model (opset 17): ``observation (n, k) -> action (n, 1)``.

    ``k`` is the policy's own input size (:attr:`NumpyActor.input_size`: 7 for the study's
    observations, 8 with the time gap); the model's doc string lists the observations.

    The graph is Gemm + Relu per hidden layer, Gemm + Tanh, then the affine map of
    ``[-1, 1]`` to ``[action_low, action_high]`` (P / P_max), in float32. It is built from the
    weights directly with ``onnx.helper`` (no tracing), so it needs only the ``onnx``
    package (``pip install 'aisfollow[onnx]'``). A policy's power-rate bound
    (:attr:`NumpyActor.power_rate_limit_w_s`) acts on the vessel's power, outside the
    graph: the doc string states it, and whoever runs the model applies it; so does a
    coast guard (:attr:`NumpyActor.coast_guard`).

    Parameters
    ----------
    actor
        The actor (e.g. from :func:`load_policy`).
    path
        The ``.onnx`` file to write (atomically).
    """
    try:
        import onnx
        from onnx import TensorProto, helper, numpy_helper
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConfigError(
            "ONNX export needs the onnx package: pip install 'aisfollow[onnx]'"
        ) from exc
    inputs = actor.weights[0].shape[1]
    nodes, initialisers = [], []
    current = "observation"
    for k, (w, b) in enumerate(zip(actor.weights, actor.biases, strict=True)):
        initialisers += [
            numpy_helper.from_array(np.asarray(w, np.float32), f"layers.{k}.weight"),
            numpy_helper.from_array(np.asarray(b, np.float32), f"layers.{k}.bias"),
        ]
        nodes.append(
            helper.make_node(
                "Gemm", [current, f"layers.{k}.weight", f"layers.{k}.bias"], [f"z{k}"], transB=1
            )
        )
        last = k == len(actor.weights) - 1
        nodes.append(helper.make_node("Tanh" if last else "Relu", [f"z{k}"], [f"h{k}"]))
        current = f"h{k}"
    half_range = (actor.action_high - actor.action_low) / 2.0
    initialisers += [
        numpy_helper.from_array(np.array([half_range], np.float32), "half_range"),
        numpy_helper.from_array(np.array([actor.action_low + half_range], np.float32), "centre"),
    ]
    nodes += [
        helper.make_node("Mul", [current, "half_range"], ["scaled"]),
        helper.make_node("Add", ["scaled", "centre"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "aisfollow_actor",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["n", inputs])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["n", 1])],
        initialisers,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="aisfollow"
    )
    names = ", ".join(actor.observation.names) if actor.observation else f"{inputs} inputs"
    model.doc_string = f"Vessel-following actor: normalised observation ({names}) -> P / P_max."
    if actor.power_rate_limit_w_s > 0:
        model.doc_string += (
            f" The power moves towards it by at most {actor.power_rate_limit_w_s:g} W/s"
        )
        if actor.power_cut_rate_limit_w_s > 0:
            model.doc_string += f" up and {actor.power_cut_rate_limit_w_s:g} W/s down"
        model.doc_string += " (apply outside the model)."
    if actor.coast_guard is not None:
        model.doc_string += coast_guard_doc_string(actor.coast_guard)
    onnx.checker.check_model(model)
    with atomic_path(path) as tmp:
        onnx.save(model, str(tmp))
