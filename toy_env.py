"""A 2D pymunk push/reach benchmark, standing in for LIBERO; its scripted experts are in `experts.py`.

Reading order: after the method files (`moh.py` ... `policy.py`), then `experts.py`.
The paper's evidence (arXiv 2511.19433, section "Simulation Experiments") comes from LIBERO's
suites, from short to long; `TASKS` mirrors that structure on a table seen from above:

- "reach":     reach a small target and stop on it (tight tolerance): short, precision;
- "push":      push a block into a goal region: closed-loop contact control;
- "detour":    reach a goal behind an obstacle that the expert passes left or right at random,
               and stop on it: multimodal demonstrations, where re-deciding every few steps can
               dither, with a precise ending (reach's tolerance);
- "fork":      drive up a long common stretch to a junction, then turn to the left or the right
               goal, as a small cue in the observation says: the cue matters only for actions
               about 25 steps ahead (foresight);
- "push-park": push the block into its goal, then park the agent on a small spot: long and
               multi-stage, with a precise ending.

Physics follows PushT (zero gravity, damping 0 so a pushed body stops when no longer pushed, a
circular agent driven toward commanded target positions by a PD law at 10 Hz), with one change:
the agent is a dynamic body (PushT's is kinematic), so walls stop it and it cannot squeeze the
block through them. Units are centimetres on a 100 x 100 table.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pymunk

TASKS = ("reach", "push", "detour", "fork", "push-park")
MAX_STEPS = {"reach": 40, "push": 80, "detour": 60, "fork": 80, "push-park": 120}

SIZE = 100.0  # the table is [0, SIZE]^2
AGENT_R, BLOCK_HALF, OBSTACLE_R = 3.0, 4.0, 10.0
KP, KD = 100.0, 20.0  # PD gains, as PushT
MAX_SPEED = 60.0  # the agent's speed limit, cm/s
SUBSTEPS, DT = 5, 0.02  # 5 physics substeps of 20 ms: one control step is 0.1 s (10 Hz)
REACH_TOL, STOP_SPEED, GOAL_TOL = 1.5, 2.0, 8.0
FINE_TOL = 0.75  # reach's and detour's stop tolerance: half of REACH_TOL, a precise ending
FORK_RISE, FORK_ARM, CUE_SHIFT = 68.0, 35.0, 3.0  # junction above the start; goals beside it; cue (cm)
FORK_SPEED = 30.0  # the expert's speed on the common stretch (cm/s): the split comes ~25 steps in
OBS_DIM, ACT_DIM = 10 + len(TASKS), 2
AGENT_XY = slice(0, 2)  # where the agent's position sits in the observation (action units)


@dataclass
class Episode:
    """One demonstration: observations[t] is what actions[t] answered."""

    observations: np.ndarray  # (T, OBS_DIM) float32
    actions: np.ndarray  # (T, ACT_DIM) float32
    seed: int
    out_of_steps: bool = False  # ended at the step limit without success (neither succeeded nor failed)


# ---------------------------------------------------------------------------------------
# The environment
# ---------------------------------------------------------------------------------------


def _agent_velocity(body, gravity, damping, dt):
    # The agent ignores the space's damping 0 (meant for the block) and keeps a speed limit.
    pymunk.Body.update_velocity(body, gravity, 1.0, dt)
    speed = body.velocity.length
    if speed > MAX_SPEED:
        body.velocity = body.velocity * (MAX_SPEED / speed)


class ToyEnv(gym.Env):
    """One environment class for all tasks; the task is a one-hot in the observation.

    Observation (14,), each in [-1, 1]: the agent's position (p / 50 - 1) and velocity, then the
    block, the goal and the aux point (the reach target's twin, the obstacle, or the parking spot)
    relative to the agent ((p - agent) / 100), then the one-hot task id. Egocentric offsets are
    what a small network needs to act on; tasks without a block report it at the table's centre.
    Action (2,) in [-1, 1]: the target position of the agent's PD controller, scaled as the
    observation's positions (target = 50 * (action + 1) cm); actions outside are clipped.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str, render_mode: str | None = None):
        if task not in TASKS:
            raise ValueError(f"task: expected one of {TASKS}, got {task!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.task, self.render_mode = task, render_mode
        self.task_id = TASKS.index(task)
        self.max_steps = MAX_STEPS[task]
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self.space, self.done, self.side = None, False, 0.0

    # -- world -------------------------------------------------------------------------

    def _build(self, agent: np.ndarray, block: np.ndarray | None) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 0.0
        walls = [((0, 0), (SIZE, 0)), ((SIZE, 0), (SIZE, SIZE)), ((SIZE, SIZE), (0, SIZE)),
                 ((0, SIZE), (0, 0))]
        for a, b in walls:
            seg = pymunk.Segment(space.static_body, a, b, 2.0)
            seg.friction = 0.5
            space.add(seg)
        self.agent = pymunk.Body(5.0, pymunk.moment_for_circle(5.0, 0, AGENT_R))
        self.agent.velocity_func = _agent_velocity
        self.agent.position = tuple(agent)
        agent_shape = pymunk.Circle(self.agent, AGENT_R)
        agent_shape.friction = 1.0
        space.add(self.agent, agent_shape)
        self.block = None
        if self.task in ("push", "push-park"):
            # A square block that does not turn (infinite moment): the agent's push on its flat
            # bottom face moves it straight ahead and friction drags it sideways, so pushing is
            # stable enough for a policy that replans only every few steps.
            self.block = pymunk.Body(1.0, float("inf"))
            self.block.position = tuple(block)
            block_shape = pymunk.Poly.create_box(self.block, (2 * BLOCK_HALF, 2 * BLOCK_HALF))
            block_shape.friction = 1.0
            space.add(self.block, block_shape)
        if self.task == "detour":
            obstacle = pymunk.Circle(space.static_body, OBSTACLE_R, tuple(self.aux))
            obstacle.friction = 0.5
            space.add(obstacle)
        self.space = space

    def _sample_layout(self, rng: np.random.Generator):
        """Start positions (agent, block or None) and the goal and aux points."""
        u = lambda lo, hi: rng.uniform(lo, hi, 2)  # noqa: E731
        far = lambda p, q, d: np.linalg.norm(p - q) >= d  # noqa: E731
        while True:
            agent = u(10, 90)
            if self.task == "reach":
                goal = u(10, 90)
                aux = goal.copy()
                ok = far(agent, goal, 15) and not far(agent, goal, 35)
            elif self.task == "fork":  # a common stretch up to the junction, then left or right
                junction = np.array([rng.uniform(40, 60), rng.uniform(78, 84)])
                agent = junction - np.array([rng.uniform(-2, 2), FORK_RISE])
                self.side = rng.choice([-1.0, 1.0])
                goal = junction + np.array([self.side * FORK_ARM, 0.0])
                aux = junction
                ok = True
            elif self.task == "detour":
                agent = np.array([rng.uniform(35, 65), rng.uniform(8, 15)])
                goal = np.array([rng.uniform(35, 65), rng.uniform(85, 92)])
                aux = (agent + goal) / 2 + rng.uniform(-3, 3, 2)  # the obstacle, between them
                ok = True
            else:  # push up to a goal near the top; the agent starts behind the block, give or take
                goal = np.array([rng.uniform(35, 65), rng.uniform(75, 85)])
                angle = rng.uniform(-np.pi / 6, np.pi / 6)
                block = goal - rng.uniform(15, 30) * np.array([np.sin(angle), np.cos(angle)])
                aux = u(10, 90)
                away = (block - goal) / max(np.linalg.norm(block - goal), 1e-9)
                side = np.array([-away[1], away[0]])
                agent = block + away * rng.uniform(10, 20) + side * rng.uniform(-3, 3)
                ok = True
                if self.task == "push-park":  # longer: a push, then a drive to a far parking spot
                    ok = far(aux, goal, 45) and far(aux, block, 10)
            if ok:
                break
        self.goal, self.aux = goal, aux
        return agent, (block if self.task in ("push", "push-park") else None)

    # -- gymnasium API -----------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._build(*self._sample_layout(self.np_random))
        self.steps, self.done = 0, False
        return self._obs(), self._info()

    def step(self, action):
        if self.space is None:
            raise gym.error.ResetNeeded("step() called before reset()")
        if self.done:
            raise gym.error.ResetNeeded("step() called after the episode ended (terminated or truncated); call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACT_DIM,):
            raise ValueError(f"action: expected shape ({ACT_DIM},), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action: expected finite values, got {a}")
        target = (np.clip(a, -1.0, 1.0) + 1.0) * (SIZE / 2)
        body = self.agent
        for _ in range(SUBSTEPS):
            pos, vel = body.position, body.velocity
            body.force = (body.mass * (KP * (target[0] - pos.x) - KD * vel.x),
                          body.mass * (KP * (target[1] - pos.y) - KD * vel.y))
            self.space.step(DT)
        self.steps += 1
        info = self._info()
        terminated = info["is_success"] or info["failed"]
        truncated = (not terminated) and self.steps >= self.max_steps
        self.done = terminated or truncated
        return self._obs(), float(info["is_success"]), terminated, truncated, info

    def state(self) -> dict[str, np.ndarray]:
        """The true state in cm (what the scripted expert reads)."""
        s = {"agent": np.array(self.agent.position), "agent_vel": np.array(self.agent.velocity),
             "goal": self.goal, "aux": self.aux}
        s["block"] = np.array(self.block.position) if self.block is not None else np.full(2, SIZE / 2)
        return s

    def _obs(self) -> np.ndarray:
        s = self.state()
        agent = s["agent"]
        rel = lambda p: np.clip((p - agent) / SIZE, -1.0, 1.0)  # noqa: E731
        onehot = np.eye(len(TASKS))[self.task_id]
        # The fork's goal slot shows the junction shifted CUE_SHIFT toward the goal's side, not the
        # goal: the side is read off the small difference between the goal and aux slots.
        goal = s["aux"] + np.array([self.side * CUE_SHIFT, 0.0]) if self.task == "fork" else s["goal"]
        return np.concatenate([np.clip(agent / (SIZE / 2) - 1.0, -1, 1), np.clip(s["agent_vel"] / MAX_SPEED, -1, 1),
                               rel(s["block"]), rel(goal), rel(s["aux"]), onehot]).astype(np.float32)

    def _info(self) -> dict:
        s = self.state()
        parked = lambda p, tol=REACH_TOL: (np.linalg.norm(s["agent"] - p) < tol  # noqa: E731
                                           and np.linalg.norm(s["agent_vel"]) < STOP_SPEED)
        block_in = np.linalg.norm(s["block"] - s["goal"]) < GOAL_TOL
        failed = False
        if self.task in ("reach", "detour"):
            success = parked(s["goal"], FINE_TOL)
        elif self.task == "fork":  # near the other goal: the wrong branch was taken, the episode ends
            success = np.linalg.norm(s["agent"] - s["goal"]) < 2 * REACH_TOL
            failed = np.linalg.norm(s["agent"] - (2 * s["aux"] - s["goal"])) < FORK_ARM / 3
        elif self.task == "push":
            success = block_in
        else:
            success = block_in and parked(s["aux"])
        return {"is_success": bool(success), "failed": bool(failed), "task": self.task}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.space is None:
            raise gym.error.ResetNeeded("render() called before reset(): there is no scene to draw yet")
        px = 200
        yy, xx = _grid(px)
        img = np.full((px, px, 3), 245, np.uint8)
        s = self.state()

        def disc(center, radius, color, square=False):
            cx, cy = center * px / SIZE
            dx, dy, r = np.abs(xx - cx), np.abs(yy - (px - cy)), radius * px / SIZE
            img[np.maximum(dx, dy) <= r if square else dx**2 + dy**2 <= r**2] = color

        if self.task == "fork":  # the other goal in pale red, the junction and the cue in grey
            disc(2 * s["aux"] - s["goal"], 2 * REACH_TOL, (240, 190, 190))
            disc(s["aux"], 1.0, (150, 150, 150))
            disc(s["aux"] + np.array([self.side * CUE_SHIFT, 0.0]), 1.0, (90, 90, 90))
        disc(s["goal"], GOAL_TOL if self.block is not None else 2 * REACH_TOL, (150, 220, 150))
        if self.task == "detour":
            disc(s["aux"], OBSTACLE_R, (90, 90, 90))
        if self.task == "push-park":
            disc(s["aux"], 2 * REACH_TOL, (150, 180, 240))
        if self.block is not None:
            disc(s["block"], BLOCK_HALF, (220, 140, 60), square=True)
        disc(s["agent"], AGENT_R, (60, 90, 200))
        return img


@functools.lru_cache(maxsize=2)
def _grid(px: int) -> tuple[np.ndarray, np.ndarray]:
    return np.mgrid[0:px, 0:px]


def make(task: str, render_mode: str | None = None) -> ToyEnv:
    """A fresh environment for `task` (one of TASKS)."""
    return ToyEnv(task, render_mode)
