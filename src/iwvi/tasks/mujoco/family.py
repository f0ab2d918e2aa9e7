"""A task family over any MuJoCo model: per-task scales of model fields, batched stepping.

:class:`MujocoFamily` turns an MJCF model into a :class:`~iwvi.tasks.TaskFamily`. Each task
parameter scales model fields (body masses, dof damping, geom friction, gravity, actuator
gear), on every element or on named ones (:class:`FieldScale`). ``dynamics`` steps all ``B``
states at once, each in a model that holds its own task's scales, through
``mujoco.rollout`` (one call, ``frame_skip`` substeps each); the models, one per distinct
parameter row of the batch, are kept in a pool and rewritten only where a task's parameters
changed.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import torch
from mujoco import rollout

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.laws import ParamLaw

__all__ = ["FIELDS", "FieldScale", "MujocoFamily", "gymnasium_model"]

FIELDS = {
    "body_mass": mujoco.mjtObj.mjOBJ_BODY,
    "body_inertia": mujoco.mjtObj.mjOBJ_BODY,
    "dof_damping": mujoco.mjtObj.mjOBJ_JOINT,
    "geom_friction": mujoco.mjtObj.mjOBJ_GEOM,
    "actuator_gear": mujoco.mjtObj.mjOBJ_ACTUATOR,
    "gravity": None,
}
"""The model fields a parameter can scale, and the kind of element its ``names`` name
(``dof_damping`` is named by joint: every dof of the joint is scaled; ``gravity`` is the
vector ``opt.gravity`` and takes no names)."""

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class FieldScale:
    """One model field a task parameter multiplies: ``field`` (a key of :data:`FIELDS`) on
    the elements ``names`` (``None``: all of them).

    Example:
        >>> FieldScale("dof_damping", names=("bthigh", "fthigh"))
        FieldScale(field='dof_damping', names=('bthigh', 'fthigh'))
    """

    field: str
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.field not in FIELDS:
            raise ValueError(f"FieldScale: field={self.field!r}; expected one of {list(FIELDS)}")
        if self.field == "gravity" and self.names is not None:
            raise ValueError("FieldScale: field='gravity' takes no names (it is one vector)")


def gymnasium_model(env_id: str) -> tuple[Path, int]:
    """The MJCF file and frame skip of an installed gymnasium MuJoCo env (``"HalfCheetah-v5"``),
    read from the gymnasium package (nothing is copied or downloaded).

    Example:
        >>> path, frame_skip = gymnasium_model("HalfCheetah-v5")
        >>> path.name, frame_skip
        ('half_cheetah.xml', 5)
    """
    import gymnasium as gym

    try:
        env = gym.make(env_id)
    except gym.error.Error as err:
        raise ValueError(f"model={env_id!r} is not a gymnasium env id ({err})") from None
    try:
        unwrapped = env.unwrapped
        if not hasattr(unwrapped, "fullpath"):
            raise ValueError(f"model={env_id!r}: the gymnasium env is not a MuJoCo env")
        return Path(unwrapped.fullpath), int(unwrapped.frame_skip)
    finally:
        env.close()


def _element_ids(model: mujoco.MjModel, scale: FieldScale) -> np.ndarray:
    """The rows of ``scale.field`` that ``scale.names`` name (all rows for ``None``)."""
    field, kind = scale.field, FIELDS[scale.field]
    if field == "gravity":
        return np.arange(3)
    rows = len(getattr(model, field))
    if scale.names is None:
        return np.arange(rows)
    ids = []
    for name in scale.names:
        element = mujoco.mj_name2id(model, kind, name)
        if element < 0:
            raise ValueError(
                f"FieldScale({field!r}): the model has no {kind.name[6:].lower()} {name!r}"
            )
        if field != "dof_damping":
            ids.append(element)
            continue
        start = model.jnt_dofadr[element]
        end = model.jnt_dofadr[element + 1] if element + 1 < model.njnt else model.nv
        ids.extend(range(start, end))
    return np.asarray(ids, dtype=np.int64)


def _joint_coordinates(model: mujoco.MjModel, joint: int, velocity: bool) -> list[str]:
    """Names of a joint's qpos (or qvel) entries: ``<joint>`` for a hinge or slide,
    ``<joint>_<i>`` for the entries of a ball or free joint."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) or f"joint{joint}"
    size = {0: (7, 6), 1: (4, 3), 2: (1, 1), 3: (1, 1)}[int(model.jnt_type[joint])][velocity]
    return [name] if size == 1 else [f"{name}_{i}" for i in range(size)]


class MujocoFamily(TaskFamily):
    """A family of MuJoCo models whose fields are scaled per task.

    The state is ``(qpos without excluded coordinates, qvel)``: coordinates the dynamics do
    not depend on (the root's x of a runner on a flat floor) are left out and set to their
    ``qpos0`` value before each step. ``state_names`` read ``<joint>_pos`` / ``<joint>_vel``.
    The action is the actuators' controls within their ``ctrlrange``; each step holds it for
    ``frame_skip`` physics substeps. States may live on any device: the physics runs on the
    CPU in float64, so tensors on another device are copied to the host and back, and the
    next state has the dtype and device of ``state``.

    Args:
        model: an MJCF file, or a gymnasium MuJoCo env id whose model is read from the
            installed gymnasium package (:func:`gymnasium_model`).
        params: the law of the task parameters (its names are the parameter names).
        scales: for each parameter name, the :class:`FieldScale` (or several) it multiplies.
        frame_skip: physics substeps per step; ``None``: the gymnasium env's (ids only).
        exclude_qpos: qpos coordinates left out of the state, as slide/hinge joint names or
            qpos indices.
        qpos_noise: initial qpos = ``qpos0 + U(−qpos_noise, qpos_noise)`` per coordinate.
        qvel_noise: initial qvel = ``qvel_noise · N(0, 1)`` (``qvel_law="normal"``) or
            ``U(−qvel_noise, qvel_noise)`` (``"uniform"``).
        horizon: episode length in steps.
        name: the family's short name.

    Subclasses implement :meth:`reward` (a batched torch function of the pre-step state and
    action). Example (the reward of a runner: forward velocity minus a control cost):

        >>> from iwvi.tasks.laws import LogUniform
        >>> class Cheetah(MujocoFamily):
        ...     def reward(self, state, action):
        ...         return state[..., self.state_names.index("rootx_vel")] - 0.1 * action.pow(2).sum(-1)
        >>> family = Cheetah("HalfCheetah-v5", LogUniform([0.5], [2.0], names=["damping"]),
        ...     {"damping": FieldScale("dof_damping")}, exclude_qpos=["rootx"])
        >>> s = family.sample_initial_state((4,), torch.Generator().manual_seed(0))
        >>> a = torch.zeros(4, family.action_dim)
        >>> family.step(s, a, family.sample_params((4,))).shape, family.state_dim
        (torch.Size([4, 17]), 17)
    """

    angle_dims: tuple[int, ...] = ()

    def __init__(
        self,
        model: str | Path,
        params: ParamLaw,
        scales: Mapping[str, FieldScale | Sequence[FieldScale]],
        frame_skip: int | None = None,
        exclude_qpos: Sequence[str | int] = (),
        qpos_noise: float = 0.1,
        qvel_noise: float = 0.1,
        qvel_law: str = "normal",
        horizon: int = 200,
        name: str = "mujoco",
    ) -> None:
        path = Path(model)
        if path.suffix.lower() != ".xml":
            path, skip = gymnasium_model(str(model))
            frame_skip = skip if frame_skip is None else frame_skip
        elif not path.is_file():
            raise ValueError(f"model={str(model)!r}: no such MJCF file")
        if frame_skip is None or frame_skip < 1:
            raise ValueError(f"frame_skip={frame_skip}; expected an int >= 1")
        if qvel_law not in ("normal", "uniform"):
            raise ValueError(f"qvel_law={qvel_law!r}; expected 'normal' or 'uniform'")
        self.model_path, self.frame_skip = path, int(frame_skip)
        self.base = mujoco.MjModel.from_xml_path(str(path))
        base = self.base
        self.name, self.horizon = name, int(horizon)
        self.param_names = tuple(params.names)
        self.action_names = tuple(
            mujoco.mj_id2name(base, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator{i}"
            for i in range(base.nu)
        )
        unlimited = [
            n
            for n, lim in zip(self.action_names, base.actuator_ctrllimited, strict=True)
            if not lim
        ]
        if unlimited:
            raise ValueError(
                f"model {path.name}: actuators {unlimited} have no ctrlrange; expected bounded controls"
            )
        low, high = base.actuator_ctrlrange.T
        super().__init__(low.tolist(), high.tolist(), params)
        self.qpos_kept = self._kept_qpos(exclude_qpos)
        qpos_names = [n for j in range(base.njnt) for n in _joint_coordinates(base, j, False)]
        qvel_names = [n for j in range(base.njnt) for n in _joint_coordinates(base, j, True)]
        self.state_names = tuple(
            [f"{qpos_names[i]}_pos" for i in self.qpos_kept] + [f"{n}_vel" for n in qvel_names]
        )
        self.qpos_noise, self.qvel_noise, self.qvel_law = qpos_noise, qvel_noise, qvel_law
        self.scales = self._resolve_scales(scales)
        self.template = np.zeros(mujoco.mj_stateSize(base, _STATE_SPEC))
        data = mujoco.MjData(base)
        mujoco.mj_getState(base, data, self.template, _STATE_SPEC)
        self.qpos_columns = 1 + self.qpos_kept  # the state vector: time, qpos, qvel, ...
        self.qvel_columns = 1 + base.nq + np.arange(base.nv)
        self.data = data
        self.pool: list[mujoco.MjModel] = []
        self.pool_params = np.empty((0, params.dim))

    def _kept_qpos(self, exclude: Sequence[str | int]) -> np.ndarray:
        excluded = set()
        for item in exclude:
            if isinstance(item, str):
                joint = mujoco.mj_name2id(self.base, mujoco.mjtObj.mjOBJ_JOINT, item)
                if joint < 0 or self.base.jnt_type[joint] not in (2, 3):
                    raise ValueError(
                        f"exclude_qpos: {item!r} is not a slide or hinge joint of the model"
                    )
                excluded.add(int(self.base.jnt_qposadr[joint]))
            elif 0 <= int(item) < self.base.nq:
                excluded.add(int(item))
            else:
                raise ValueError(
                    f"exclude_qpos: {item!r}; expected a joint name or a qpos index < {self.base.nq}"
                )
        return np.asarray([i for i in range(self.base.nq) if i not in excluded], dtype=np.int64)

    def _resolve_scales(
        self, scales: Mapping[str, FieldScale | Sequence[FieldScale]]
    ) -> list[tuple[int, str, np.ndarray]]:
        unknown = set(scales) - set(self.param_names)
        missing = set(self.param_names) - set(scales)
        if unknown or missing:
            raise ValueError(
                f"scales: keys {sorted(scales)}; expected the parameter names {list(self.param_names)}"
            )
        resolved = []
        for index, name in enumerate(self.param_names):
            entries = scales[name]
            for scale in (entries,) if isinstance(entries, FieldScale) else entries:
                resolved.append((index, scale.field, _element_ids(self.base, scale)))
        return resolved

    # -- the per-task models ------------------------------------------------------------
    def _field(self, model: mujoco.MjModel, field: str) -> np.ndarray:
        return model.opt.gravity if field == "gravity" else getattr(model, field)

    def models_for(self, params: np.ndarray) -> list[mujoco.MjModel]:
        """One model per row of ``params`` ``[n, param_dim]``, each holding that row's scales
        (the pool grows to ``n``; a model is rewritten only where its row changed)."""
        n = len(params)
        while len(self.pool) < n:
            self.pool.append(copy.deepcopy(self.base))
        if len(self.pool_params) < n:
            grown = np.full((n, params.shape[1]), np.nan)
            grown[: len(self.pool_params)] = self.pool_params
            self.pool_params = grown
        changed = np.flatnonzero((self.pool_params[:n] != params).any(-1))
        if len(changed):
            fields = {field for _, field, _ in self.scales}
            factors = {f: np.ones((len(changed), *self._field(self.base, f).shape)) for f in fields}
            for index, field, rows in self.scales:
                factors[field][:, rows] *= params[changed, index].reshape(
                    -1, *[1] * (factors[field].ndim - 1)
                )
            for k, i in enumerate(changed):
                for field, factor in factors.items():
                    self._field(self.pool[i], field)[:] = self._field(self.base, field) * factor[k]
            self.pool_params[changed] = params[changed]
        return self.pool[:n]

    # -- the TaskFamily interface ----------------------------------------------------------
    def sample_initial_state(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        dev = generator.device if generator is not None else device
        nq, nv = len(self.qpos_kept), self.base.nv
        qpos0 = torch.as_tensor(self.base.qpos0[self.qpos_kept], dtype=torch.float32, device=dev)
        u = torch.rand((*batch_shape, nq), generator=generator, device=dev)
        qpos = qpos0 + self.qpos_noise * (2 * u - 1)
        if self.qvel_law == "normal":
            qvel = self.qvel_noise * torch.randn(
                (*batch_shape, nv), generator=generator, device=dev
            )
        else:
            u = torch.rand((*batch_shape, nv), generator=generator, device=dev)
            qvel = self.qvel_noise * (2 * u - 1)
        return torch.cat((qpos, qvel), -1)

    def dynamics(self, state, action, params) -> torch.Tensor:
        batch = state.shape[:-1]
        s = state.detach().reshape(-1, self.state_dim).to("cpu", torch.float64).numpy()
        a = action.detach().reshape(-1, self.action_dim).to("cpu", torch.float64).numpy()
        p = params.detach().reshape(-1, self.param_dim).to("cpu", torch.float64).numpy()
        p = np.broadcast_to(p, (len(s), self.param_dim))
        initial = np.tile(self.template, (len(s), 1))
        nk = len(self.qpos_kept)
        initial[:, self.qpos_columns] = s[:, :nk]
        initial[:, self.qvel_columns] = s[:, nk:]
        control = np.repeat(a[:, None, :], self.frame_skip, axis=1)
        # one model per distinct task: a [tasks, steps] batch needs `tasks` models, not one a row
        distinct, row_model = np.unique(p, axis=0, return_inverse=True)
        pool = self.models_for(np.ascontiguousarray(distinct))
        models = [pool[i] for i in row_model.reshape(-1)]
        trajectory, _ = rollout.rollout(models, self.data, initial, control)
        last = trajectory[:, -1]
        nxt = np.concatenate((last[:, self.qpos_columns], last[:, self.qvel_columns]), -1)
        return torch.from_numpy(nxt).to(state.device, state.dtype).reshape(*batch, self.state_dim)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(model={self.model_path.name!r}, params={self.params!r}, "
            f"frame_skip={self.frame_skip}, horizon={self.horizon})"
        )
