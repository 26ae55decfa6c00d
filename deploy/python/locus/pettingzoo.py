"""A PettingZoo-style parallel env over one ``locus.Env``, without PettingZoo itself.

It follows PettingZoo's ``ParallelEnv`` API (``possible_agents``, ``agents``,
``observation_space(agent)``, ``action_space(agent)``, ``reset(seed, options)`` returning
``(observations, infos)``, ``step(actions)`` returning ``(observations, rewards, terminations,
truncations, infos)``, ``state()`` for a centralized critic), so code written for it runs on this
env; the spaces are small stand-ins with gymnasium's attribute names (``shape``, ``dtype``,
``low``, ``high``, ``n``, ``sample()``, ``contains()``), not gymnasium's classes.

Every agent gets the team reward. The legal actions of each agent are ``infos[agent]["action_mask"]``
(a bool array of 11), and the env's layout map, the input of a policy's layout encoder, is
``infos[agent]["layout"]``. When the episode ends (a majority flag, the source reached, or the step
limit) every agent terminates or truncates together and ``agents`` becomes empty.
"""

import numpy as np

from locus._locus import NUM_ACTIONS, Env, derive_seed


class Box:
    """A box of ``shape`` and ``dtype`` between ``low`` and ``high`` (gymnasium's names)."""

    def __init__(self, low, high, shape, dtype):
        self.low = np.full(shape, low, dtype=dtype)
        self.high = np.full(shape, high, dtype=dtype)
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)

    def sample(self, rng=None):
        rng = rng if rng is not None else np.random.default_rng()
        return rng.uniform(self.low, self.high).astype(self.dtype)

    def contains(self, x):
        x = np.asarray(x)
        return x.shape == self.shape and bool(np.all(x >= self.low) and np.all(x <= self.high))

    def __repr__(self):
        return f"Box({self.low.min()}, {self.high.max()}, {self.shape}, {self.dtype})"


class Discrete:
    """The actions ``0 .. n - 1`` (gymnasium's names); ``sample(mask)`` draws a legal one."""

    def __init__(self, n):
        self.n = int(n)
        self.shape = ()
        self.dtype = np.dtype(np.int64)

    def sample(self, mask=None, rng=None):
        rng = rng if rng is not None else np.random.default_rng()
        if mask is None:
            return int(rng.integers(self.n))
        legal = np.flatnonzero(np.asarray(mask))
        return int(rng.choice(legal))

    def contains(self, x):
        return isinstance(x, (int, np.integer)) and 0 <= int(x) < self.n

    def __repr__(self):
        return f"Discrete({self.n})"


class ParallelEnv:
    """One locus env as a PettingZoo parallel env (see the module's docstring)."""

    metadata = {"name": "locus_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, config, seed=1, render_mode=None):
        self._env = Env(config, seed)
        self._seed = seed
        self._episodes = 0
        self.render_mode = render_mode
        n = self._env.num_agents
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents = []
        obs = Box(0.0, np.inf, self._env.obs_shape, np.float32)
        self.observation_spaces = {a: obs for a in self.possible_agents}
        self.action_spaces = {a: Discrete(NUM_ACTIONS) for a in self.possible_agents}
        self.state_space = Box(0.0, np.inf, (n,) + tuple(self._env.critic_obs_shape), np.float32)

    @property
    def num_agents(self):
        return len(self.agents)

    @property
    def max_num_agents(self):
        return len(self.possible_agents)

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def reset(self, seed=None, options=None):
        """Starts an episode. ``seed`` (an int) restarts the episode stream at that seed: the
        next episodes are those of ``locus-eval --seed seed``; ``options={"episode_seed": s}``
        plays the episode of that seed (``State::Reset(s)``) instead."""
        if seed is not None:
            self._seed = int(seed)
            self._episodes = 0
        episode_seed = (options or {}).get("episode_seed")
        if episode_seed is None:
            episode_seed = derive_seed(self._seed, [self._episodes])
        self._episodes += 1
        obs, info = self._env.reset(episode_seed=int(episode_seed))
        self.agents = list(self.possible_agents)
        return self._split(obs), self._infos(info)

    def step(self, actions):
        if not self.agents:
            raise ValueError("step after the episode ended: call reset() first")
        missing = [a for a in self.possible_agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {', '.join(missing)}")
        team = np.array([int(actions[a]) for a in self.possible_agents], dtype=np.int32)
        obs, reward, terminated, truncated, info = self._env.step(team)
        observations, infos = self._split(obs), self._infos(info)
        rewards = {a: float(reward) for a in self.agents}
        terminations = {a: bool(terminated) for a in self.agents}
        truncations = {a: bool(truncated) for a in self.agents}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self):
        """The centralized critic's observation of every agent, [N, C', n, n]."""
        return self._env.critic_observation()

    def render(self):
        return self._env.ascii()

    def close(self):
        pass

    @property
    def unwrapped(self):
        return self

    @property
    def env(self):
        """The ``locus.Env`` underneath (scenario, source, obstacles, ...)."""
        return self._env

    def _split(self, obs):
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self, info):
        out = {}
        for i, a in enumerate(self.possible_agents):
            d = {"action_mask": info["action_mask"][i], "layout": info["layout"],
                 "cell": tuple(int(v) for v in info["cells"][i]),
                 "reading_cpm": int(info["readings"][i])}
            if "episode" in info:
                d["episode"] = {k: v[0].item() for k, v in info["episode"].items()}
            out[a] = d
        return out


def parallel_env(config, seed=1, render_mode=None):
    """A ``ParallelEnv`` of ``config`` (a path or text), PettingZoo's constructor name."""
    return ParallelEnv(config, seed=seed, render_mode=render_mode)
