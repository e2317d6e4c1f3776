"""The paper's Table 1 rows as presets of one algorithm.

The paper: Gao et al., "A Sequential Decision Algorithm of Reinforcement Learning for Composite Action Space",
IEEE Access; the algorithm is its section III, the rows are its Table 1 (section IV.B).

=========  ===========  =========================================  ==========
row        blocks       composite action                           baseline
=========  ===========  =========================================  ==========
MA2DBT     DeLighT      split (one token per sub-action)           ``MA2DBT``'s default
MA2DT      DeLighT      split                                      ``gae``
MA2T       vanilla      split                                      ``gae``
MAT        vanilla      product (one token per agent, MAT's view)  ``gae``
=========  ===========  =========================================  ==========

Each preset only changes defaults: every argument of :class:`~sb3_ma2dbt.ma2dbt.ma2dbt.MA2DBT` can still be
passed, and ``policy_kwargs`` given by the user override the preset's. ``MAT`` also takes the reference
MAT code's training defaults (PKU-MARL/Multi-Agent-Transformer: lr 5e-4, clip 0.2, 15 epochs, one
minibatch per rollout, entropy 0.01, grad-norm 10, Huber value loss with δ 10, 1 block, width 64, 1 head)
and MAT's own block semantics, as ``transformer_kwargs={"norm": "post", "cross_attention": "mat"}``
(:class:`~sb3_ma2dbt.common.transformer.TransformerConfig`): post-LN vanilla blocks, and a decoder whose
second attention takes the encoder output of each token's agent as query and residual and the action stream
as keys/values (causally). These options run on the torch decoding path (the compiled path declines them).
Passing ``transformer_kwargs`` merges with the preset's (the user's keys win), so
``transformer_kwargs={"norm": "pre", "cross_attention": "standard"}`` gives MA2T's blocks with the product view.
"""

from __future__ import annotations

from typing import Any

from sb3_ma2dbt.ma2dbt.ma2dbt import MA2DBT

__all__ = ["MA2DT", "MA2T", "MAT"]


def _merge(preset: dict[str, Any], given: dict[str, Any] | None) -> dict[str, Any]:
    """The preset's policy kwargs overridden by the user's (``transformer_kwargs`` merged key by key)."""
    merged = {**preset, **(given or {})}
    if "transformer_kwargs" in preset and given and given.get("transformer_kwargs") is not None:
        merged["transformer_kwargs"] = {**preset["transformer_kwargs"], **given["transformer_kwargs"]}
    return merged


class MA2DT(MA2DBT):
    """MA2DT: MA2DBT with GAE advantages instead of the critic baseline (DeLighT blocks, split actions).

    :param policy: the policy or an env id (see :class:`MA2DBT`)
    :param env: the env (see :class:`MA2DBT`)
    :param baseline: the advantage (``"gae"`` for this row)
    :param policy_kwargs: policy options, over the preset's ``block="delight", split_actions=True``
    :param kwargs: every other argument of :class:`MA2DBT`
    """

    PRESET_POLICY_KWARGS: dict[str, Any] = {"block": "delight", "split_actions": True}  # noqa: RUF012

    def __init__(
        self,
        policy: Any = "MlpPolicy",
        env: Any = None,
        baseline: str = "gae",
        policy_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy, env, baseline=baseline, policy_kwargs=_merge(self.PRESET_POLICY_KWARGS, policy_kwargs), **kwargs
        )


class MA2T(MA2DT):
    """MA2T: vanilla transformer blocks, split actions, GAE advantages (the DeLighT ablation).

    :param policy: the policy or an env id (see :class:`MA2DBT`)
    :param env: the env (see :class:`MA2DBT`)
    :param baseline: the advantage (``"gae"`` for this row)
    :param policy_kwargs: policy options, over the preset's ``block="vanilla", split_actions=True``
    :param kwargs: every other argument of :class:`MA2DBT`
    """

    PRESET_POLICY_KWARGS: dict[str, Any] = {"block": "vanilla", "split_actions": True}  # noqa: RUF012


class MAT(MA2DT):
    """MAT (Wen et al., NeurIPS 2022): one token per agent over the product of its sub-actions, MAT's blocks, GAE.

    :param policy: the policy or an env id (see :class:`MA2DBT`)
    :param env: the env (see :class:`MA2DBT`)
    :param baseline: the advantage (``"gae"`` for this row)
    :param policy_kwargs: policy options, over the preset's vanilla / product view / width 64 / 1 block / 1 head /
        post-LN / MAT cross-attention (``transformer_kwargs`` are merged key by key)
    :param learning_rate: MAT's 5e-4
    :param n_epochs: MAT's 15
    :param batch_size: None (MAT's one minibatch): the whole rollout, ``n_steps × n_envs``
    :param clip_range: MAT's 0.2
    :param ent_coef: MAT's 0.01
    :param max_grad_norm: MAT's 10
    :param kwargs: every other argument of :class:`MA2DBT`
    """

    PRESET_POLICY_KWARGS: dict[str, Any] = {  # noqa: RUF012
        "block": "vanilla",
        "split_actions": False,
        "d_model": 64,
        "n_blocks": 1,
        "n_head": 1,
        "transformer_kwargs": {"norm": "post", "cross_attention": "mat"},
    }

    def __init__(
        self,
        policy: Any = "MlpPolicy",
        env: Any = None,
        baseline: str = "gae",
        policy_kwargs: dict[str, Any] | None = None,
        learning_rate: float = 5e-4,
        n_epochs: int = 15,
        batch_size: int | None = None,
        clip_range: float = 0.2,
        ent_coef: float = 0.01,
        max_grad_norm: float = 10.0,
        **kwargs: Any,
    ) -> None:
        self._one_minibatch = batch_size is None
        super().__init__(
            policy,
            env,
            baseline=baseline,
            policy_kwargs=policy_kwargs,
            learning_rate=learning_rate,
            n_epochs=n_epochs,
            batch_size=batch_size or 1,
            clip_range=clip_range,
            ent_coef=ent_coef,
            max_grad_norm=max_grad_norm,
            **kwargs,
        )

    def _setup_model(self) -> None:
        if getattr(self, "_one_minibatch", False):
            self.batch_size = self.n_steps * self.n_envs
        super()._setup_model()
