"""The exploration MDP (:mod:`torchslam.mdp`) as a natively batched Gymnasium vector environment.

One environment step is one leg: every copy that is not being reset runs its leg in one batched
:meth:`torchslam.rollout.Simulator.leg` call (no Python environment per copy). An episode is the PSDP /
gradient learner's ``T``-leg episode: a start state of PSDP's proposal distribution
(:func:`torchslam.mdp.sample_start_states`, ``K`` waypoints), ``T`` legs, after every leg the waypoint
list shifts by one and a new waypoint is drawn (:func:`torchslam.mdp.shift_waypoints`); ``terminated``
at leg ``T``, never ``truncated`` (gamma = 1: the return of legs ``1..T`` telescopes to ``u_1 - u_{T+1}``
less the corridor penalties).

Spaces (``K`` = ``window``, default ``T``; ``L`` landmark slots)

* observation ``"waypoints"`` (the paper's, footnote 1): ``(2K + 1,)`` float32 ``[r_1 / s, b_1 / pi, ...,
  r_K / s, b_K / pi, n / T]`` with ``r_k, b_k`` the robot-frame range [m] and bearing [rad] of waypoint
  ``k`` from the *estimated* pose (:func:`torchslam.mdp.waypoint_features`), ``s`` = ``world.max_travel``
  [m] and ``n`` the 0-based leg index;
* observation ``"belief"`` (an ablation: the policy also sees the filter's belief): the above followed by
  ``sqrt(diag P_xx) / sigma_0`` (3, the pose standard deviations over the initial ones) and, per landmark
  slot, ``[mapped, r / s, b / pi, sqrt(tr P_ll) / 1 m]`` of its estimate (zeros while unmapped), ``4L``;
* action ``"box"``: ``Box(-1, 1, (3,))`` mapped linearly onto the spline box ``[lo, hi]``
  (:class:`~torchslam.spline.ActionRanges`), clipped: ``a = lo + (hi - lo) (clip(x, -1, 1) + 1) / 2``;
* action ``"discrete"``: ``Discrete(A)``, an index into PSDP's sampled action set ``(A, 3)``.

Reward of a leg: ``u_before - u_after - c`` with ``u`` the configured uncertainty metric
(:func:`torchslam.mdp.uncertainty`) and ``c`` the exact corridor penalty
(:func:`torchslam.mdp.corridor_penalty`, 0 when the corridor is off). ``info`` holds, per copy, the leg's
``reached`` flag (``False``: stopped by the step cap), its metrics (``pose_trace``, ``pose_det``,
``map_trace_mapped``, ``map_sse_mapped``, ``path_length``, ``steps``, ``max_line_distance``,
``penalty``) and ``leg`` (its 1-based index); ``info["_<key>"]`` masks the copies that ran a leg.

Autoreset (``AutoresetMode.NEXT_STEP``, Gymnasium's default): the step after a copy terminates resets it
(its observation is the new episode's first, reward 0, not terminated) and runs no leg for it.
``reset(options={"reset_mask": m})`` resets only the copies of ``m (num_envs,)`` (what the SB3 adapter
uses to reset a finished copy at once).

Seeding: ``reset(seed=s)`` fixes every stream. Reset call ``j`` draws start states for all copies from
``(s, "reset", j)`` and the reset copies take theirs; step call ``k`` draws the leg noise of all copies
from ``GroupedNoise(rows, (s, "leg", k), num_envs)`` and the new waypoints from ``(s, "waypoints", k)``,
so a copy's draws do not depend on which other copies are running. The same seed and actions give the
same observations, rewards and infos.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from torch import Tensor

from ..mdp import (
    METRICS,
    StartStates,
    check_corridor,
    corridor_penalty,
    sample_start_states,
    uncertainty,
    waypoint_features,
)
from ..noise import GroupedNoise, derive_seed
from ..rollout import Simulator
from ..spline import ActionRanges
from ..types import Belief
from ..world import WorldSettings, sample_next_waypoint

OBSERVATIONS = ("waypoints", "belief")
ACTIONS = ("box", "discrete")
INFO_KEYS = (
    "reached",
    "pose_trace",
    "pose_det",
    "map_trace_mapped",
    "map_sse_mapped",
    "path_length",
    "steps",
    "max_line_distance",
    "penalty",
    "leg",
)


@dataclass(frozen=True)
class EnvSettings:
    """The environment's plain values (the simulator and the action set are passed as objects).

    Attributes:
        horizon: ``T`` legs per episode.
        window: ``K`` waypoints observed (``None``: ``T``, as PSDP's policies see).
        observation: ``"waypoints"`` or ``"belief"`` (module docstring).
        action: ``"box"`` or ``"discrete"``.
        metric: the uncertainty of the reward, ``"trace"`` or ``"det"``.
        corridor_width: [m] the corridor of Sec. IV-D; ``None``: off.
        corridor_penalty: [reward units] its exact penalty.
        world: the world start states are drawn in.
    """

    horizon: int = 1
    window: int | None = None
    observation: str = "waypoints"
    action: str = "box"
    metric: str = "trace"
    corridor_width: float | None = None
    corridor_penalty: float = 100.0
    world: WorldSettings = WorldSettings()

    def __post_init__(self) -> None:
        for name in ("horizon", "window"):
            v = getattr(self, name)
            if v is None and name == "window":
                continue
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation: must be one of {list(OBSERVATIONS)}, got {self.observation!r}")
        if self.action not in ACTIONS:
            raise ValueError(f"action: must be one of {list(ACTIONS)}, got {self.action!r}")
        if self.metric not in METRICS:
            raise ValueError(f"metric: must be one of {list(METRICS)}, got {self.metric!r}")
        check_corridor(self.corridor_width, self.corridor_penalty)

    @property
    def K(self) -> int:
        return self.horizon if self.window is None else self.window


def box_bounds(box: ActionRanges) -> tuple[Tensor, Tensor]:
    """``(lo, hi)``, each ``(3,)`` float64, of the spline box ``[s_0, alpha (rad), s_1]``."""
    lo = torch.tensor([box.start_scale[0], box.arrival_angle[0], box.end_scale[0]], dtype=torch.float64)
    hi = torch.tensor([box.start_scale[1], box.arrival_angle[1], box.end_scale[1]], dtype=torch.float64)
    return lo, hi


def box_action(x: Tensor, lo: Tensor, hi: Tensor) -> Tensor:
    """``(B, 3)`` spline actions of normalised actions ``x (B, 3)``: ``lo + (hi - lo) (clip(x) + 1) / 2``."""
    lo, hi = lo.to(x), hi.to(x)
    return lo + (hi - lo) * (x.clamp(-1.0, 1.0) + 1.0) * 0.5


def observe(
    belief: Belief,
    waypoints: Tensor,
    leg: Tensor,
    *,
    horizon: int,
    travel_scale: float,
    observation: str = "waypoints",
    pose_std0: Tensor | None = None,
) -> Tensor:
    """``(B, D)`` observations (module docstring) of beliefs, the next ``K`` waypoints ``(B, K, 2)`` and
    the 0-based leg index ``leg (B,)``. ``pose_std0 (3,)``: the initial pose standard deviations (belief)."""
    f = waypoint_features(belief.pose, waypoints)
    scale = f.new_tensor([1.0 / travel_scale, 1.0 / math.pi]).repeat(waypoints.shape[1])
    wf = f * scale
    wf[:, 1::2] = wf[:, 1::2].clamp(-1.0, 1.0)  # a bearing of pi may round to 1 ulp above it
    parts = [wf, (leg.to(f.dtype) / horizon)[:, None]]
    if observation == "belief":
        P = belief.cov
        std = torch.diagonal(P[:, :3, :3], dim1=-2, dim2=-1).clamp_min(0).sqrt()
        parts.append(std / pose_std0.to(std).clamp_min(1e-12))
        L = belief.initialized.shape[1]
        if L:
            lm = belief.mean[:, 3:].reshape(-1, L, 2)
            lf = waypoint_features(belief.pose, lm).reshape(-1, L, 2) * f.new_tensor(
                [1.0 / travel_scale, 1.0 / math.pi]
            )
            idx = torch.arange(L, device=P.device)
            blocks = P[:, 3:, 3:].reshape(-1, L, 2, L, 2)[:, idx, :, idx, :]  # (L, B, 2, 2)
            tr = torch.diagonal(blocks, dim1=-2, dim2=-1).sum(-1).clamp_min(0).sqrt().mT  # (B, L)
            m = belief.initialized.to(f.dtype)
            lmf = torch.cat((m[..., None], lf * m[..., None], (tr * m)[..., None]), -1)
            parts.append(lmf.flatten(1))
    return torch.cat(parts, dim=1)


def observation_size(settings: EnvSettings, num_landmarks: int) -> int:
    """``D`` of :func:`observe`."""
    d = 2 * settings.K + 1
    return d + 3 + 4 * num_landmarks if settings.observation == "belief" else d


def observation_bounds(settings: EnvSettings, num_landmarks: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)``, each ``(D,)`` float32, of :func:`observe`: ranges and standard deviations in
    ``[0, inf)``, bearings in ``[-1, 1]`` (over pi), the leg index in ``[0, 1]``, the mapped flag in ``[0, 1]``."""
    inf = np.inf
    lo, hi = [0.0, -1.0] * settings.K + [0.0], [inf, 1.0] * settings.K + [1.0]
    if settings.observation == "belief":
        lo, hi = lo + [0.0] * 3, hi + [inf] * 3
        lo, hi = lo + [0.0, 0.0, -1.0, 0.0] * num_landmarks, hi + [1.0, inf, 1.0, inf] * num_landmarks
    return np.array(lo, dtype=np.float32), np.array(hi, dtype=np.float32)


class ExplorationVectorEnv(VectorEnv):
    """``num_envs`` copies of the ``T``-leg exploration MDP stepped as one batch (module docstring).

    Args:
        num_envs: copies ``B``.
        sim: the simulator (only its public :meth:`~torchslam.rollout.Simulator.leg` is called).
        settings: :class:`EnvSettings`.
        pose_cov: ``(3, 3)`` initial pose covariance of the filter.
        box: the spline box of ``action="box"``.
        action_set: ``(A, 3)`` PSDP's action set (``action="discrete"``).
        dtype, device: of the simulation (observations and rewards come out as float32 / float64 numpy).

    Attributes:
        states: the copies' current :class:`~torchslam.mdp.StartStates` (true pose, belief, landmarks,
            waypoints), ``leg (B,)`` the 0-based index of each copy's next leg.
        legs: legs simulated since construction (leg accounting; autoreset steps simulate none).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        *,
        sim: Simulator,
        settings: EnvSettings = EnvSettings(),
        pose_cov: Tensor,
        box: ActionRanges = ActionRanges(),
        action_set: Tensor | None = None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        if not (isinstance(num_envs, int) and not isinstance(num_envs, bool) and num_envs >= 1):
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        s = settings
        if s.action == "discrete" and (
            action_set is None or action_set.dim() != 2 or action_set.shape[1] != 3
        ):
            raise ValueError("action_set: action='discrete' needs an (A, 3) action set")
        self.num_envs, self.sim, self.settings = num_envs, sim, s
        self.dtype, self.device = dtype, torch.device(device)
        self.pose_cov = pose_cov.to(torch.float64)
        self.lo, self.hi = box_bounds(box)
        self.box = box
        self.action_set = None if action_set is None else action_set.to(device=self.device, dtype=dtype)
        L = s.world.num_landmarks
        D = observation_size(s, L)
        self.single_observation_space = spaces.Box(*observation_bounds(s, L), (D,), np.float32)
        if s.action == "box":
            self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        else:
            self.single_action_space = spaces.Discrete(int(self.action_set.shape[0]))
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.pose_std0 = torch.diagonal(self.pose_cov).sqrt()
        self.legs = 0
        self.states: StartStates | None = None
        self.leg = torch.zeros(num_envs, dtype=torch.long)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._seed: int | None = None
        self._resets = self._steps = 0

    # seeding and resets ---------------------------------------------------------------------------------
    def _fresh(self) -> StartStates:
        """Start states for every copy from the stream of the next reset call."""
        if self._seed is None:  # an unseeded reset: a seed drawn from numpy's global entropy
            self._seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint64)[0] >> 1)
        g = torch.Generator().manual_seed(derive_seed(self._seed, "reset", self._resets))
        self._resets += 1
        st = sample_start_states(
            self.num_envs,
            num_waypoints=self.settings.K,
            world=self.settings.world,
            pose_cov=self.pose_cov,
            generator=g,
            dtype=torch.float64,
        )
        return st.to(device=self.device, dtype=self.dtype)

    def _replace(self, mask: Tensor, new: StartStates) -> None:
        """Copies ``mask (B,)`` take ``new``'s states and restart at leg 0."""
        if self.states is None:
            self.states = new
        else:
            m = mask.to(self.device)

            def w(a: Tensor, b: Tensor) -> Tensor:
                return torch.where(m.view(-1, *([1] * (a.dim() - 1))), b, a)

            old = self.states
            self.states = StartStates(
                w(old.true_pose, new.true_pose),
                Belief(*(w(a, b) for a, b in zip(old.belief, new.belief))),
                w(old.landmarks, new.landmarks),
                w(old.waypoints, new.waypoints),
            )
        self.leg = torch.where(mask.cpu(), torch.zeros_like(self.leg), self.leg)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every copy (or those of ``options["reset_mask"]``); ``seed`` restarts every stream."""
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        if isinstance(seed, list):  # Gymnasium's per-copy seeds: one stream keyed by all of them
            seed = derive_seed(*seed)
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
            self._seed, self._resets, self._steps = int(seed), 0, 0
        mask = (options or {}).get("reset_mask")
        if mask is None or self.states is None:
            mask = np.ones(self.num_envs, dtype=bool)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask: want ({self.num_envs},) bools, got shape {mask.shape}")
        self._replace(torch.from_numpy(mask), self._fresh())
        self._autoreset[mask] = False
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        st = self.states
        o = observe(
            st.belief,
            st.waypoints,
            self.leg.to(self.device),
            horizon=self.settings.horizon,
            travel_scale=self.settings.world.max_travel,
            observation=self.settings.observation,
            pose_std0=self.pose_std0,
        )
        return o.to(torch.float32).cpu().numpy()

    # one leg --------------------------------------------------------------------------------------------
    def spline_actions(self, actions: np.ndarray | Tensor) -> Tensor:
        """``(B, 3)`` spline actions of a batch of environment actions (box: ``(B, 3)``; discrete: ``(B,)``)."""
        a = torch.as_tensor(np.asarray(actions))
        if self.settings.action == "box":
            if a.shape != (self.num_envs, 3):
                raise ValueError(f"actions: want ({self.num_envs}, 3) box actions, got {tuple(a.shape)}")
            return box_action(a.to(device=self.device, dtype=self.dtype), self.lo, self.hi)
        if a.shape != (self.num_envs,) or a.is_floating_point():
            raise ValueError(
                f"actions: want ({self.num_envs},) integer indices, got {tuple(a.shape)} {a.dtype}"
            )
        A = self.action_set.shape[0]
        if bool(((a < 0) | (a >= A)).any()):
            raise ValueError(f"actions: indices must be in [0, {A}), got {a.tolist()}")
        return self.action_set[a.long().to(self.device)]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One leg for every copy not being reset (module docstring)."""
        if self.states is None:
            raise RuntimeError("step: call reset() first")
        B, s = self.num_envs, self.settings
        spline = self.spline_actions(actions)
        k = self._steps
        self._steps += 1
        reward = np.zeros(B, dtype=np.float64)
        terminated = np.zeros(B, dtype=bool)
        run = ~self._autoreset
        info: dict[str, Any] = {}  # every key in every step; "_<key>" masks the copies that ran a leg
        for key in INFO_KEYS:
            dt = bool if key == "reached" else np.int64 if key in ("steps", "leg") else np.float64
            info[key], info["_" + key] = np.zeros(B, dtype=dt), run.copy()
        if self._autoreset.any():  # NEXT_STEP: the copies that ended last step start a new episode
            self._replace(torch.from_numpy(self._autoreset.copy()), self._fresh())
        rows = torch.from_numpy(np.flatnonzero(run)).to(self.device)
        if rows.numel():
            st = self.states
            bel = Belief(*(x[rows] for x in st.belief))
            u0 = uncertainty(bel, s.metric)
            gen = torch.Generator(device=self.device).manual_seed(derive_seed(self._seed, "leg", k))
            with torch.no_grad():
                res = self.sim.leg(
                    true_pose=st.true_pose[rows],
                    belief=bel,
                    landmarks=st.landmarks[rows],
                    goal=st.waypoints[rows, 0],
                    action=spline[rows],
                    noise=GroupedNoise(rows, gen, B),
                )
            self.legs += int(rows.numel())
            c = corridor_penalty(res.max_line_distance, s.corridor_width, s.corridor_penalty)
            r = u0 - uncertainty(res.belief, s.metric) - c
            # the waypoint transition: a new waypoint for every copy (a stream independent of the rows)
            wg = torch.Generator().manual_seed(derive_seed(self._seed, "waypoints", k))
            w = s.world
            new = sample_next_waypoint(
                st.waypoints[:, -1].to(torch.float64).cpu(), w.min_travel, w.max_travel, w.size, generator=wg
            ).to(device=self.device, dtype=self.dtype)
            wps = torch.cat((st.waypoints[rows, 1:], new[rows][:, None]), dim=1)
            mean, cov, init = (x.clone() for x in st.belief)
            mean[rows], cov[rows], init[rows] = res.belief
            tp, wp = st.true_pose.clone(), st.waypoints.clone()
            tp[rows], wp[rows] = res.true_pose, wps
            self.states = StartStates(tp, Belief(mean, cov, init), st.landmarks, wp)
            r_np = rows.cpu().numpy()
            self.leg[rows.cpu()] += 1
            reward[r_np] = r.double().cpu().numpy()
            leg_info = {
                "reached": res.reached,
                "pose_trace": res.pose_trace,
                "pose_det": res.pose_det,
                "map_trace_mapped": res.map_trace_mapped,
                "map_sse_mapped": res.map_sse_mapped,
                "path_length": res.path_length,
                "steps": res.steps,
                "max_line_distance": res.max_line_distance,
                "penalty": c,
                "leg": self.leg[rows.cpu()],
            }
            for key, v in leg_info.items():
                info[key][r_np] = v.detach().cpu().numpy()
        terminated = self.leg.numpy() >= s.horizon
        terminated &= run
        self._autoreset = terminated.copy()
        return self._obs(), reward, terminated, np.zeros(B, dtype=bool), info

    def close_extras(self, **kwargs: Any) -> None:
        self.states = None


class ExplorationEnv(gym.Env):
    """The single-environment view: one copy of :class:`ExplorationVectorEnv` (``gymnasium.make``).

    The episode ends with ``terminated`` at leg ``T``; stepping after that without ``reset`` is an error.
    Arguments as :class:`ExplorationVectorEnv` less ``num_envs``.
    """

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        self.vec = ExplorationVectorEnv(1, **kwargs)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self._done = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and self.vec._seed is None:  # the first unseeded reset: Gymnasium's np_random
            seed = int(self.np_random.integers(0, 2**62))
        obs, _ = self.vec.reset(seed=seed)
        self._done = False
        return obs[0], {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("step: the episode has ended; call reset()")
        obs, r, term, trunc, info = self.vec.step(np.asarray(action)[None])
        self._done = bool(term[0])
        one = {k: v[0] for k, v in info.items() if not k.startswith("_")}
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), one
