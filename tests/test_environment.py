"""Proof that the pinned environment runs together.

Each test drives one stack (brax PPO on MJX, MJX stepping, evosax, TRL DPO with PEFT, AlpacaEval import)
far enough to show real behaviour, with budgets small enough for a 2-core CPU machine. Nothing here
downloads anything: models, tokenizers and data are built in the test, and the Hugging Face Hub is set
offline.

Run with ``pytest -m slow tests/test_environment.py``.
"""

from __future__ import annotations

import functools
import math
import os

import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _offline(monkeypatch):
    """Keep every library in this module off the network."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("TRANSFORMERS_OFFLINE", "1")
    monkeypatch.setenv("WANDB_DISABLED", "true")
    monkeypatch.setenv("TOKENIZERS_PARALLELISM", "false")


# --------------------------------------------------------------------------------------------------
# JAX / MuJoCo / brax
# --------------------------------------------------------------------------------------------------

_PENDULUM_XML = """
<mujoco model="two_link">
  <option timestep="0.01"/>
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" mass="1"/>
      <body name="lower" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" mass="1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="1"/>
    <motor joint="elbow" gear="1"/>
  </actuator>
</mujoco>
"""


def test_mjx_step_advances_and_stays_finite():
    import jax
    import jax.numpy as jp
    import mujoco
    import numpy as np
    from mujoco import mjx

    mj_model = mujoco.MjModel.from_xml_string(_PENDULUM_XML)
    model = mjx.put_model(mj_model)
    data = mjx.put_data(mj_model, mujoco.MjData(mj_model))
    data = data.replace(ctrl=jp.array([0.5, -0.5]))

    step = jax.jit(mjx.step)
    qpos0 = np.asarray(data.qpos)
    for _ in range(20):
        data = step(model, data)

    qpos = np.asarray(data.qpos)
    qvel = np.asarray(data.qvel)
    assert float(data.time) == pytest.approx(20 * mj_model.opt.timestep, rel=1e-5)
    assert np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))
    assert not np.allclose(qpos, qpos0), "gravity and torques should move the arm"

    # The same model stepped by native MuJoCo lands close by (float32 MJX against float64 native).
    mj_data = mujoco.MjData(mj_model)
    mj_data.ctrl[:] = [0.5, -0.5]
    for _ in range(20):
        mujoco.mj_step(mj_model, mj_data)
    np.testing.assert_allclose(qpos, mj_data.qpos, atol=1e-2)

    # vmap over a batch of states works too (what brax does under the hood).
    batch = jax.vmap(lambda c: data.replace(ctrl=c))(jp.zeros((4, 2)))
    batch = jax.jit(jax.vmap(mjx.step, in_axes=(None, 0)))(model, batch)
    assert batch.qpos.shape == (4, mj_model.nq)
    assert np.all(np.isfinite(np.asarray(batch.qpos)))


@pytest.fixture(scope="module")
def hopper():
    """brax's Hopper on the MJX backend, with jitted reset and step (compiled once per module)."""
    import jax
    import jax.numpy as jp
    from brax import envs

    env = envs.get_environment("hopper", backend="mjx")

    def strong(tree):
        # brax's step returns a few weakly typed leaves (ctrl, done, a Python-float metric) where
        # reset returns strongly typed ones, so a plain jax.jit(env.step) compiles twice when its
        # output is fed back in (about 10 s each here). Casting every leaf to its own dtype makes
        # them all strongly typed.
        def cast(x):
            x = jp.asarray(x)
            return x.astype(x.dtype)

        return jax.tree_util.tree_map(cast, tree)

    reset = jax.jit(lambda key: strong(env.reset(key)))
    step = jax.jit(lambda state, action: strong(env.step(state, action)))
    return env, reset, step


def test_brax_mjx_env_reset_and_step(hopper):
    import jax
    import jax.numpy as jp
    import numpy as np

    env, reset, step = hopper
    assert env.observation_size == 11
    assert env.action_size == 3

    state = reset(jax.random.PRNGKey(0))
    obs0 = np.asarray(state.obs)
    assert obs0.shape == (11,)
    assert np.all(np.isfinite(obs0))
    for _ in range(3):
        state = step(state, jp.full((env.action_size,), 0.3))
    if hasattr(step, "_cache_size"):  # private jax API: checked only where it exists
        assert step._cache_size() == 1, "env.step was compiled more than once"

    assert np.all(np.isfinite(np.asarray(state.obs)))
    assert np.isfinite(float(state.reward))
    assert not np.allclose(np.asarray(state.obs), obs0), "the hopper should have moved"
    assert float(state.done) in (0.0, 1.0)


def test_brax_ppo_trains_on_mjx(hopper):
    import jax
    import numpy as np
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env, reset, _ = hopper
    network_factory = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(16, 16),
        value_hidden_layer_sizes=(16, 16),
    )
    snapshots = []
    # One training epoch of 2 training steps x 2 minibatches x 8 envs x 8 unroll steps. Evaluation
    # is off: brax's evaluator would compile the physics a third time (reset, training, eval).
    make_policy, params, metrics = ppo.train(
        environment=env,
        num_timesteps=256,
        episode_length=32,
        num_envs=8,
        num_evals=1,
        run_evals=False,
        unroll_length=8,
        batch_size=8,
        num_minibatches=2,
        num_updates_per_batch=1,
        learning_rate=1e-3,
        normalize_observations=True,
        network_factory=network_factory,
        seed=0,
        policy_params_fn=lambda step, make, p: snapshots.append((step, p)),
    )

    assert len(params) == 3  # (normalizer, policy, value)
    leaves = jax.tree_util.tree_leaves(params)
    assert leaves and all(np.all(np.isfinite(np.asarray(x))) for x in leaves)

    # Training ran: the step counter reached the budget and the policy weights moved.
    assert [s for s, _ in snapshots] == [0, 256]
    init_policy = jax.tree_util.tree_leaves(snapshots[0][1][1])
    final_policy = jax.tree_util.tree_leaves(params[1])
    assert any(not np.allclose(a, b) for a, b in zip(init_policy, final_policy))
    # With run_evals=False the returned metrics are the last epoch's training metrics.
    for name in ("training/policy_loss", "training/v_loss", "training/total_loss"):
        assert np.isfinite(float(metrics[name])), (name, metrics)

    # The trained policy acts on an observation of the environment.
    obs = reset(jax.random.PRNGKey(1)).obs
    for deterministic in (True, False):
        policy = make_policy(params, deterministic=deterministic)
        action, _ = jax.jit(policy)(obs, jax.random.PRNGKey(2))
        action = np.asarray(action)
        assert action.shape == (env.action_size,)
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)


def test_evosax_open_es_ask_tell_minimises():
    import jax
    import jax.numpy as jp
    import numpy as np
    import optax
    from evosax.algorithms import Open_ES

    target = jp.array([1.0, -2.0, 0.5, 3.0])

    def loss(x):
        return jp.sum((x - target) ** 2, axis=-1)

    mean = jp.zeros(4)
    # evosax's defaults (SGD with lr 1e-3, std 1.0) barely move in 50 generations: pass the
    # optimiser and std schedule explicitly, as the seed does (Adam, decaying sigma).
    es = Open_ES(
        population_size=16,
        solution=mean,
        optimizer=optax.adam(learning_rate=0.1),
        std_schedule=optax.exponential_decay(init_value=0.1, transition_steps=1, decay_rate=0.999),
    )
    params = es.default_params
    key = jax.random.PRNGKey(0)
    key, k_init = jax.random.split(key)
    state = es.init(k_init, mean, params)

    key, k_ask, k_tell = jax.random.split(key, 3)
    population, state = es.ask(k_ask, state, params)
    assert population.shape == (16, 4)
    # Antithetic sampling (on by default): the second half mirrors the first around the mean.
    np.testing.assert_allclose(
        np.asarray(population[:8] + population[8:]), np.asarray(2 * mean)[None].repeat(8, 0), atol=1e-5
    )
    fitness = loss(population)
    state, metrics = es.tell(k_tell, population, fitness, state, params)
    assert np.all(np.isfinite(np.asarray(state.mean)))
    assert float(loss(state.mean)) < float(loss(mean)), "one step should move towards the minimum"

    # A few more generations keep improving: it minimises.
    @jax.jit
    def generation(state, key):
        k_ask, k_tell = jax.random.split(key)
        pop, state = es.ask(k_ask, state, params)
        state, _ = es.tell(k_tell, pop, loss(pop), state, params)
        return state, None

    state, _ = jax.lax.scan(generation, state, jax.random.split(key, 50))
    assert float(loss(state.mean)) < 0.1 * float(loss(mean))


# --------------------------------------------------------------------------------------------------
# torch / transformers / TRL / PEFT
# --------------------------------------------------------------------------------------------------

_WORDS = (
    "the a robot ant walks runs falls jumps fast slowly forward backward left right and then "
    "stops turns good bad answer question is what how why please tell me about"
).split()


def _tiny_tokenizer():
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    specials = ["<pad>", "<unk>", "<bos>", "<eos>"]
    vocab = {tok: i for i, tok in enumerate(specials + _WORDS)}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<bos>",
        eos_token="<eos>",
    )


def _preference_rows(n=8):
    import random

    rng = random.Random(0)
    rows = []
    for _ in range(n):
        prompt = "tell me how the " + rng.choice(["robot", "ant"]) + " walks"
        rows.append(
            {
                "prompt": prompt,
                "chosen": " the ant walks forward fast and then turns left",
                "rejected": " the robot falls " + rng.choice(["backward", "left", "right"]),
            }
        )
    return rows


def test_trl_dpo_lora_step(tmp_path):
    import torch
    from datasets import Dataset
    from peft import LoraConfig
    from transformers import LlamaConfig, LlamaForCausalLM
    from trl import DPOConfig, DPOTrainer

    torch.manual_seed(0)
    tokenizer = _tiny_tokenizer()
    assert tokenizer("the ant walks")["input_ids"] == [
        tokenizer.convert_tokens_to_ids(w) for w in ("the", "ant", "walks")
    ]

    config = LlamaConfig(
        vocab_size=len(tokenizer),
        hidden_size=64,
        intermediate_size=128,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_key_value_heads=4,
        max_position_embeddings=128,
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
    )
    model = LlamaForCausalLM(config)

    dataset = Dataset.from_list(_preference_rows())
    args = DPOConfig(
        output_dir=str(tmp_path / "dpo"),
        max_steps=2,
        per_device_train_batch_size=4,
        learning_rate=1e-3,
        beta=0.1,
        logging_steps=1,
        save_strategy="no",
        report_to=[],
        use_cpu=True,
        bf16=False,
        fp16=False,
        dataloader_num_workers=0,
        seed=0,
    )
    peft_config = LoraConfig(
        r=8,
        lora_alpha=16,
        lora_dropout=0.0,
        target_modules=["q_proj", "v_proj"],
        task_type="CAUSAL_LM",
    )
    trainer = DPOTrainer(
        model=model,
        args=args,
        train_dataset=dataset,
        processing_class=tokenizer,
        peft_config=peft_config,
    )
    # Only the LoRA adapters train.
    trainable = [n for n, p in trainer.model.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n for n in trainable)

    before = {n: p.detach().clone() for n, p in trainer.model.named_parameters() if p.requires_grad}
    trainer.train()

    assert trainer.state.global_step == 2
    losses = [h["loss"] for h in trainer.state.log_history if "loss" in h]
    assert len(losses) == 2
    assert all(math.isfinite(x) for x in losses)
    # A random LoRA-B starts at zero, so the policy equals the reference at step 0: loss = log 2.
    assert losses[0] == pytest.approx(math.log(2), abs=1e-3)
    margins = [h["rewards/margins"] for h in trainer.state.log_history if "rewards/margins" in h]
    assert margins and all(math.isfinite(x) for x in margins)
    changed = any(
        not torch.equal(before[n], p.detach())
        for n, p in trainer.model.named_parameters()
        if p.requires_grad
    )
    assert changed, "the adapters should have moved"


# --------------------------------------------------------------------------------------------------
# AlpacaEval
# --------------------------------------------------------------------------------------------------


def test_alpaca_eval_imports():
    import alpaca_eval
    from alpaca_eval import constants

    assert callable(alpaca_eval.evaluate)
    # The wheel ships annotator configs (no Hub access needed to find them).
    configs_dir = os.path.join(os.path.dirname(alpaca_eval.__file__), "evaluators_configs")
    assert os.path.isdir(configs_dir)
    assert constants is not None
