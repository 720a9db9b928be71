"""A 2D pymunk push/reach benchmark with scripted demonstrations, standing in for LIBERO.

Reading order: after the method files (`moh.py` ... `policy.py`); `train_toy.py` uses it.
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
        if self.task == "reach":
            success = parked(s["goal"], FINE_TOL)
        elif self.task == "detour":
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


# ---------------------------------------------------------------------------------------
# Scripted experts
# ---------------------------------------------------------------------------------------


def _clip_step(vec: np.ndarray, max_len: float) -> np.ndarray:
    n = np.linalg.norm(vec)
    return vec if n <= max_len else vec * (max_len / n)


def _via(start: np.ndarray, end: np.ndarray, center: np.ndarray, clearance: float,
         side: float | None = None) -> np.ndarray:
    """The next waypoint from start to end that keeps `clearance` from a disc at `center`."""
    seg = end - start
    t = np.clip(np.dot(center - start, seg) / max(np.dot(seg, seg), 1e-9), 0.0, 1.0)
    if np.linalg.norm(start + t * seg - center) >= clearance or t in (0.0, 1.0):
        return end
    normal = np.array([-seg[1], seg[0]]) / max(np.linalg.norm(seg), 1e-9)
    if side is None:
        side = 1.0 if np.dot(start - center, normal) >= 0 else -1.0
    return center + side * normal * (clearance + 2.0)


class ScriptedExpert:
    """Waypoint experts with a speed limit and Gaussian action noise (ACT / ibc style)."""

    def __init__(self, task: str, rng: np.random.Generator, speed: float = 40.0, noise: float = 0.3):
        self.task, self.rng, self.noise = task, rng, noise
        self.step_len = speed * KD / KP  # the PD lag at a steady `speed` (cm/s): lead by that much
        self.side = rng.choice([-1.0, 1.0])  # the detour's mode: pass left or right

    def _goto(self, agent: np.ndarray, point: np.ndarray, step_len: float | None = None) -> np.ndarray:
        return agent + _clip_step(point - agent, self.step_len if step_len is None else step_len)

    def _push(self, s) -> np.ndarray:
        agent, block, goal = s["agent"], s["block"], s["goal"]
        u = (goal - block) / max(np.linalg.norm(goal - block), 1e-9)
        reach = AGENT_R + BLOCK_HALF / max(abs(u[1]), 0.7)  # centre to bottom face along u, + agent
        behind = block - u * (reach + 1.0)
        along = np.dot(agent - block, u)
        lateral = np.linalg.norm(agent - block - along * u)
        if along > -reach + 1.0:  # beside or in front of the block: go around it to `behind`
            return self._goto(agent, _via(agent, behind, block, AGENT_R + 1.5 * BLOCK_HALF))
        # Behind it: blend smoothly from lining up (far off the line) to pushing (on the line).
        w = np.clip(1.0 - lateral / 4.0, 0.0, 1.0)
        push = block - u * (reach - 1.5) + u * self.step_len
        return self._goto(agent, w * push + (1 - w) * behind)

    def act(self, env: ToyEnv) -> np.ndarray:
        s = env.state()
        agent = s["agent"]
        if self.task == "reach":
            target = self._goto(agent, s["goal"])
        elif self.task == "fork":  # up to just below the junction, then along the arm to the goal
            if agent[1] < s["aux"][1] - 5.0:
                target = self._goto(agent, s["aux"], FORK_SPEED * KD / KP)
            else:
                target = self._goto(agent, s["goal"])
        elif self.task == "detour":
            target = self._goto(agent, _via(agent, s["goal"], s["aux"], OBSTACLE_R + AGENT_R + 1, self.side))
        elif self.task == "push" or np.linalg.norm(s["block"] - s["goal"]) >= GOAL_TOL / 2:
            target = self._push(s)
        else:  # push-park, block delivered: go around it to the parking spot
            target = self._goto(agent, _via(agent, s["aux"], s["block"], AGENT_R + 1.5 * BLOCK_HALF + 2))
        target = target + self.rng.normal(0.0, self.noise, 2)
        return np.clip(target / (SIZE / 2) - 1.0, -1.0, 1.0).astype(np.float32)


def roll_out_expert(env, expert, seed: int) -> tuple[Episode, bool]:
    """Episode `seed` of `env` (a toy or a maze environment) driven by `expert.act(env)`, which
    reads the env's current state; returns the episode and its success."""
    obs, info = env.reset(seed=seed)
    observations, actions = [], []
    done = False
    while not done:
        action = expert.act(env)
        observations.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return Episode(np.stack(observations), np.stack(actions), seed), bool(info["is_success"])


def run_expert(task: str, seed: int) -> tuple[Episode, bool]:
    """Roll out the scripted expert on the episode `seed`; returns the episode and its success."""
    return roll_out_expert(make(task), ScriptedExpert(task, np.random.default_rng([seed, 7])), seed)


def successful_episodes(run, n_episodes: int, seed: int, task: str) -> list[Episode]:
    """The first `n_episodes` successes of `run(s)` -> (episode, success) over s = seed, seed + 1, ..."""
    demos, s = [], seed
    while len(demos) < n_episodes:
        if s - seed > 3 * n_episodes + 10:
            raise RuntimeError(f"the {task} expert failed too often ({len(demos)} of {s - seed} kept)")
        episode, success = run(s)
        if success:
            demos.append(episode)
        s += 1
    return demos


def collect_demos(task: str, n_episodes: int, seed: int = 0) -> list[Episode]:
    """`n_episodes` successful expert episodes, trying episode seeds seed, seed + 1, ..."""
    if task not in TASKS:
        raise ValueError(f"task: expected one of {TASKS}, got {task!r}")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes: expected an int >= 1, got {n_episodes!r}")
    return successful_episodes(lambda s: run_expert(task, s), n_episodes, seed, task)


def expert_success_rate(task: str, n_episodes: int, seed: int = 0) -> float:
    """The scripted expert's success rate on episode seeds seed .. seed + n_episodes - 1."""
    return float(np.mean([run_expert(task, seed + i)[1] for i in range(n_episodes)]))


# ---------------------------------------------------------------------------------------
# The suite, as train_toy.py drives it
# ---------------------------------------------------------------------------------------


class ToySuite:
    """What `train_toy.main` needs of a benchmark, for the toy's tasks (a module-level class, so a
    worker process can unpickle it; `benchmarks/pointmaze.py` defines the same for a maze).

    `origin` is where the agent's position sits in the observation: the toy's actions are target
    positions, predicted relative to it (`data.build_dataset`); None means actions as they are.
    """

    name = "toy"
    tasks = TASKS
    obs_dim, act_dim, origin = OBS_DIM, ACT_DIM, AGENT_XY
    supports_studies = True

    def key(self) -> dict:
        """What, beyond the config, determines a checkpoint trained on this suite (nothing here)."""
        return {}

    make = staticmethod(make)
    collect_demos = staticmethod(collect_demos)
    expert_success_rate = staticmethod(expert_success_rate)

    def expert_path(self, task: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """The first frame of episode `seed` and the expert's path on it, in the frame's pixels."""
        env = make(task, render_mode="rgb_array")
        env.reset(seed=seed)
        frame = env.render()
        episode, _ = run_expert(task, seed)
        xy = (episode.observations[:, AGENT_XY] + 1) / 2 * frame.shape[0]  # (T, 2), y up
        return frame, np.stack([xy[:, 0], frame.shape[0] - xy[:, 1]], axis=1)


TOY = ToySuite()
