"""Tests of the Python module `locus` (numpy only), run by ctest through tests/python.

Environment: LOCUS_SOURCE_DIR (the repository), LOCUS_EVAL (the locus-eval program the
episodes are compared against; locus-learner beside it makes a random model) and LOCUS_MODEL (a
trained model, default models/default/policy.pb); PYTHONPATH names the package's folder (the
build tree's python/, or an install's dist-packages).
"""

import json
import os
import subprocess
import tempfile
import threading
import unittest

import numpy as np

import locus

SOURCE = os.environ["LOCUS_SOURCE_DIR"]
EVAL = os.environ["LOCUS_EVAL"]
LEARNER = os.environ.get("LOCUS_LEARNER", os.path.join(os.path.dirname(EVAL), "locus-learner"))
QUICK = os.path.join(SOURCE, "deploy", "configs", "quick.textproto")
DEFAULT = os.path.join(SOURCE, "deploy", "configs", "default.textproto")
MODEL = os.environ.get("LOCUS_MODEL", os.path.join(SOURCE, "models", "default", "policy.pb"))
DEPLOYED = os.path.join(SOURCE, "models", "default", "deployed.pb")


def random_legal(rng, mask):
    """One uniformly random legal action per row of mask [..., 11]."""
    scores = rng.random(mask.shape) * mask
    return scores.argmax(axis=-1).astype(np.int32)


def run_eval(*args):
    """locus-eval's episode log (a list of records) for the given arguments."""
    with tempfile.TemporaryDirectory() as d:
        log = os.path.join(d, "episodes.jsonl")
        done = subprocess.run([EVAL, *args, "--episode-log", log, "--json"],
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise AssertionError(f"locus-eval {' '.join(args)} failed: {done.stderr}")
        with open(log) as f:
            return [json.loads(line) for line in f]


def eval_error(*args):
    done = subprocess.run([EVAL, *args], capture_output=True, text=True, check=False)
    assert done.returncode != 0, f"locus-eval {' '.join(args)} succeeded"
    return done.stderr


def episodes_of(records):
    out = {}
    for r in records:
        out.setdefault(r["episode"], []).append(r)
    return [out[k] for k in sorted(out)]


class VectorEnvTest(unittest.TestCase):
    def test_shapes_dtypes_and_reset_rule(self):
        env = locus.VectorEnv(QUICK, num_envs=8, seed=3)
        n, (c, w, _), (cc, _, _) = env.num_agents, env.obs_shape, env.critic_obs_shape
        h, wd = env.layout_shape
        obs, info = env.reset()
        self.assertEqual(obs.shape, (8, n, c, w, w))
        self.assertEqual(obs.dtype, np.float32)
        self.assertEqual(info["critic_obs"].shape, (8, n, cc, w, w))
        self.assertEqual(info["action_mask"].shape, (8, n, locus.NUM_ACTIONS))
        self.assertEqual(info["action_mask"].dtype, np.bool_)
        self.assertEqual(info["layout"].shape, (8, h, wd))
        self.assertTrue(info["reset"].all())
        rng = np.random.default_rng(0)
        ended = 0
        for _ in range(300):
            seeds = info["episode_seed"].copy()
            actions = random_legal(rng, info["action_mask"])
            obs, rew, term, trunc, info = env.step(actions)
            self.assertEqual(rew.shape, (8,))
            self.assertEqual(rew.dtype, np.float32)
            self.assertEqual(term.dtype, np.bool_)
            done = term | trunc
            np.testing.assert_array_equal(done, info["reset"])
            ep = info["episode"]
            np.testing.assert_array_equal(ep["env"], np.flatnonzero(done))
            np.testing.assert_array_equal(ep["seed"], seeds[done])
            self.assertEqual(info["final_critic_obs"].shape[0], done.sum())
            # A reset env plays a new episode of its own stream; the others go on.
            self.assertTrue((info["episode_seed"][done] != seeds[done]).all())
            np.testing.assert_array_equal(info["episode_seed"][~done], seeds[~done])
            ended += int(done.sum())
        self.assertGreater(ended, 8)

    def test_vector_env_plays_the_single_env_episodes(self):
        """Each env of a VectorEnv is Env.reset(episode_seed) stepped with the same actions."""
        vec = locus.VectorEnv(QUICK, num_envs=4, seed=5)
        obs, info = vec.reset()
        singles = [locus.Env(QUICK) for _ in range(4)]
        for e, s in enumerate(singles):
            o, i = s.reset(episode_seed=int(info["episode_seed"][e]))
            np.testing.assert_array_equal(o, obs[e])
            np.testing.assert_array_equal(i["critic_obs"], info["critic_obs"][e])
        rng = np.random.default_rng(1)
        for _ in range(200):
            actions = random_legal(rng, info["action_mask"])
            obs, rew, term, trunc, info = vec.step(actions)
            for e, s in enumerate(singles):
                o, r, t, tr, i = s.step(actions[e])
                self.assertEqual(np.float32(r), rew[e])
                self.assertEqual((t, tr), (bool(term[e]), bool(trunc[e])))
                if t or tr:
                    k = list(np.flatnonzero(info["reset"])).index(e)
                    np.testing.assert_array_equal(i["critic_obs"], info["final_critic_obs"][k])
                    o, i = s.reset(episode_seed=int(info["episode_seed"][e]))
                np.testing.assert_array_equal(o, obs[e])
                np.testing.assert_array_equal(i["action_mask"], info["action_mask"][e])
                np.testing.assert_array_equal(i["layout"], info["layout"][e])

    def test_threads_give_the_same_bits(self):
        one = locus.VectorEnv(QUICK, num_envs=16, seed=9)
        two = locus.VectorEnv(QUICK, num_envs=16, seed=9, threads=2)
        a, ia = one.reset()
        b, ib = two.reset()
        rng = np.random.default_rng(2)
        for _ in range(100):
            actions = random_legal(rng, ia["action_mask"])
            a, ra, ta, _, ia = one.step(actions)
            b, rb, tb, _, ib = two.step(actions)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(ia["critic_obs"], ib["critic_obs"])

    def test_steps_from_two_python_threads(self):
        """Two VectorEnvs stepped from two threads (the GIL released while stepping) end as
        when stepped one after the other."""
        def play(env, out):
            obs, info = env.reset()
            rng = np.random.default_rng(4)
            total = 0.0
            for _ in range(100):
                obs, rew, _, _, info = env.step(random_legal(rng, info["action_mask"]))
                total += float(rew.sum())
            out.append((total, obs))
        results = [[], []]
        threads = [threading.Thread(target=play, args=(locus.VectorEnv(QUICK, 32, seed=8), r))
                   for r in results]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        alone = []
        play(locus.VectorEnv(QUICK, 32, seed=8), alone)
        for r in results:
            self.assertEqual(r[0][0], alone[0][0])
            np.testing.assert_array_equal(r[0][1], alone[0][1])


class SameBitsAsCppTest(unittest.TestCase):
    def test_env_replays_locus_eval_episodes(self):
        """Env(config, seed) stepped with locus-eval's logged actions gives its cells,
        readings, masks, rewards and ends."""
        records = run_eval("--config", QUICK, "--episodes", "12", "--seed", "7")
        env = locus.Env(QUICK, seed=7)
        for episode in episodes_of(records):
            obs, info = env.reset()
            self.assertEqual(str(env.episode_seed), episode[0]["episode_seed"])
            self.assertEqual(env.scenario, episode[0]["scenario"])
            self.assertEqual(env.source, tuple(episode[0]["source"]) if episode[0]["source"]
                             else None)
            obstacles = {tuple(c) for c in episode[0]["obstacles"]}
            ys, xs = np.nonzero(env.obstacles)
            self.assertEqual(set(zip(xs.tolist(), ys.tolist())), obstacles)
            for rec in episode:
                actions = np.array([a["action"] for a in rec["agents"]], dtype=np.int32)
                for k, a in enumerate(rec["agents"]):
                    self.assertEqual(tuple(info["cells"][k]), tuple(a["from"]))
                    self.assertEqual(info["action_mask"][k].astype(int).tolist(), a["mask"])
                obs, reward, term, trunc, info = env.step(actions)
                for k, a in enumerate(rec["agents"]):
                    self.assertEqual(tuple(info["cells"][k]), tuple(a["cell"]))
                    self.assertEqual(int(info["readings"][k]), a["reading_cpm"])
                self.assertEqual(reward, rec["reward"])
                self.assertEqual(term, rec["terminal"])
                self.assertEqual(trunc, rec["timeout"])
                self.assertEqual(env.done, rec["done"])
                if rec["done"]:
                    self.assertEqual(info["success"], rec["success"])
                    self.assertEqual(info["episode"]["success"][0], rec["success"])
                    self.assertEqual(info.get("wrong_flag"), rec.get("wrong_flag"))

    def _play_like_locus_eval(self, policy, seed, episodes):
        env = locus.Env(policy.env_config, seed=seed)
        for episode in episodes:
            obs, info = env.reset()
            self.assertEqual(str(env.episode_seed), episode[0]["episode_seed"])
            for rec in episode:
                actions = policy.act(obs[None], info["action_mask"][None], info["layout"][None])[0]
                self.assertEqual(actions.tolist(), [a["action"] for a in rec["agents"]],
                                 f"episode {rec['episode']} step {rec['step']}")
                obs, reward, _, _, info = env.step(actions)
                self.assertEqual(reward, rec["reward"])

    def test_policy_decides_as_locus_eval(self):
        seed = 11
        records = run_eval("--model", MODEL, "--config", DEFAULT, "--episodes", "24",
                           "--seed", str(seed))
        policy = locus.Policy(MODEL, config=DEFAULT)
        self._play_like_locus_eval(policy, seed, episodes_of(records))

    def test_untrained_policy_decides_and_samples_as_locus_eval(self):
        """A random model (locus-learner init-model) on the quick config: near-uniform
        probabilities, so near-tied argmaxes and draws that differ from them."""
        with tempfile.TemporaryDirectory() as d:
            model = os.path.join(d, "random.pb")
            subprocess.run([LEARNER, "init-model", "--config", QUICK, "--out", model],
                           check=True, capture_output=True)
            seed = 12
            greedy = episodes_of(run_eval("--model", model, "--config", QUICK, "--episodes", "8",
                                          "--seed", str(seed)))
            self._play_like_locus_eval(locus.Policy(model, config=QUICK), seed, greedy)
            sampled = episodes_of(run_eval("--model", model, "--config", QUICK, "--episodes",
                                           "8", "--seed", str(seed), "--sample"))
            policy = locus.Policy(model, config=QUICK,
                                  sample_seed=locus.derive_seed(seed, [0x5A3B1E]))
            self._play_like_locus_eval(policy, seed, sampled)
            # The draws are not the argmax: the comparison above could tell them apart.
            self.assertNotEqual([[a["action"] for a in r["agents"]] for r in greedy[0]],
                                [[a["action"] for a in r["agents"]] for r in sampled[0]])

    def test_batched_decisions_equal_one_env_at_a_time(self):
        policy = locus.Policy(MODEL, config=DEFAULT)
        env = locus.VectorEnv(policy.env_config, num_envs=16, seed=2)
        obs, info = env.reset()
        rng = np.random.default_rng(3)
        for _ in range(5):
            batch = policy.act(obs, info["action_mask"], info["layout"])
            emb = policy.embed(info["layout"])
            np.testing.assert_array_equal(
                policy.act(obs, info["action_mask"], embedding=emb), batch)
            for e in range(16):
                one = policy.act(obs[e:e + 1], info["action_mask"][e:e + 1],
                                 info["layout"][e:e + 1])
                np.testing.assert_array_equal(one[0], batch[e])
            probs = policy.probs(obs, info["action_mask"], info["layout"])
            np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
            self.assertTrue((probs[~info["action_mask"]] == 0).all())
            obs, _, _, _, info = env.step(random_legal(rng, info["action_mask"]))

    def test_estimate_head_of_a_deployed_model(self):
        policy = locus.Policy(DEPLOYED, config=DEFAULT)
        self.assertTrue(policy.has_estimate)
        env = locus.VectorEnv(policy.env_config, num_envs=4, seed=2)
        obs, info = env.reset()
        est = policy.estimate(obs, info["layout"])
        self.assertEqual(est.shape, (4, env.num_agents, 2))
        self.assertTrue(np.isfinite(est).all())


class ErrorsTest(unittest.TestCase):
    def test_bad_config_names_the_field_as_cpp_does(self):
        text = "env { window: 6 }"
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "bad.textproto")
            with open(path, "w") as f:
                f.write(text)
            cpp = eval_error("--config", path, "--episodes", "1")
            with self.assertRaises(ValueError) as cm:
                locus.VectorEnv(path, 2)
            self.assertIn("env.window", str(cm.exception))
            self.assertIn(str(cm.exception), cpp)
        with self.assertRaises(ValueError) as cm:
            locus.VectorEnv(text, 2)
        self.assertIn("env.window", str(cm.exception))
        with self.assertRaises(ValueError) as cm:
            locus.Env("env { no_such_field: 1 }")
        self.assertIn("no_such_field", str(cm.exception))

    def test_actions_of_wrong_shape_type_or_legality(self):
        env = locus.VectorEnv(QUICK, 3, seed=1)
        obs, info = env.reset()
        n = env.num_agents
        with self.assertRaisesRegex(ValueError, r"actions: shape \[3\], expected \[3, 2\]"):
            env.step(np.zeros(3, dtype=np.int32))
        with self.assertRaisesRegex(ValueError, "not an integer type"):
            env.step(np.zeros((3, n), dtype=np.float32))
        bad = random_legal(np.random.default_rng(0), info["action_mask"])
        illegal = np.flatnonzero(~info["action_mask"][1, 0])
        bad[1, 0] = illegal[0] if illegal.size else 11
        with self.assertRaisesRegex(ValueError, r"env 1: agent 0: action \d+ is not legal here"):
            env.step(bad)
        bad[1, 0] = 12
        with self.assertRaisesRegex(ValueError, "action 12 is not legal"):
            env.step(bad)
        single = locus.Env(QUICK)
        with self.assertRaisesRegex(ValueError, "reset"):
            single.step(np.zeros(n, dtype=np.int32))

    def test_model_of_another_problem(self):
        cpp = eval_error("--model", MODEL, "--config", QUICK, "--episodes", "1")
        with self.assertRaises(ValueError) as cm:
            locus.Policy(MODEL, config=QUICK)
        self.assertIn(str(cm.exception), cpp)
        self.assertIn("the encoder embeds 20 x 20 layouts", str(cm.exception))
        with self.assertRaisesRegex(ValueError, "no_such_file"):
            locus.Policy(os.path.join(SOURCE, "no_such_file.pb"))

    def test_policy_inputs_of_wrong_shape(self):
        policy = locus.Policy(MODEL, config=DEFAULT)
        env = locus.VectorEnv(policy.env_config, 2, seed=1)
        obs, info = env.reset()
        with self.assertRaisesRegex(ValueError, "obs: shape"):
            policy.act(obs[:, :, :3], info["action_mask"], info["layout"])
        with self.assertRaisesRegex(ValueError, "layout= or embedding="):
            policy.act(obs, info["action_mask"])
        with self.assertRaisesRegex(ValueError, "allows no action"):
            policy.act(obs, np.zeros_like(info["action_mask"]), info["layout"])


class ParallelEnvTest(unittest.TestCase):
    def test_pettingzoo_api(self):
        env = locus.parallel_env(QUICK, seed=7)
        self.assertEqual(env.possible_agents, ["agent_0", "agent_1"])
        space = env.observation_space("agent_0")
        self.assertEqual(space.dtype, np.float32)
        self.assertEqual(env.action_space("agent_1").n, 11)
        records = episodes_of(run_eval("--config", QUICK, "--episodes", "3", "--seed", "7"))
        rng = np.random.default_rng(0)
        for episode in records:
            obs, infos = env.reset()
            self.assertEqual(env.agents, env.possible_agents)
            self.assertEqual(obs["agent_0"].shape, space.shape)
            self.assertTrue(space.contains(obs["agent_0"]))
            self.assertEqual(env.state().shape, env.state_space.shape)
            for rec in episode:
                actions = {a: rec["agents"][i]["action"] for i, a in enumerate(env.agents)}
                for i, a in enumerate(env.agents):
                    self.assertTrue(infos[a]["action_mask"][actions[a]])
                obs, rewards, terms, truncs, infos = env.step(actions)
                self.assertEqual(rewards["agent_1"], rec["reward"])
                self.assertEqual(infos["agent_0"]["reading_cpm"],
                                 rec["agents"][0]["reading_cpm"])
            self.assertEqual(env.agents, [])
            self.assertTrue(all(terms.values()) or all(truncs.values()))
            self.assertEqual(infos["agent_0"]["episode"]["success"], episode[-1]["success"])
        env.reset(seed=3)
        a = env.action_space("agent_0").sample(mask=np.eye(11, dtype=bool)[8], rng=rng)
        self.assertEqual(a, 8)
        with self.assertRaisesRegex(ValueError, "no action for agent_1"):
            env.step({"agent_0": 8})


if __name__ == "__main__":
    unittest.main()
