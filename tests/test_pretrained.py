"""The shipped models: loadable by name, accepted by name by the command-line tools, each with its model card."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_sacha import SACHA, AgentVecEnv, load_pretrained
from sb3_sacha.envs import make_pomapf
from sb3_sacha.envs.config import HEURISTIC_NORMS
from sb3_sacha.evaluation.policies import resolve_policy
from sb3_sacha.pretrained import PRETRAINED, model_card, pretrained_path
from sb3_sacha.sacha.policies import AttnCommPolicy, AttnPolicy


def small_venv(num_envs: int, num_agents: int, **kwargs) -> AgentVecEnv:
    """``num_envs`` POMAPF environments of ``num_agents`` agents on 8 x 8 maps (``kwargs`` to ``make_pomapf``)."""
    return AgentVecEnv([lambda: make_pomapf("POMAPF-v0", num_agents=num_agents, map_size=8, density=0.1, **kwargs)
                        for _ in range(num_envs)])


@pytest.mark.parametrize(("name", "policy"), [("sacha", AttnPolicy), ("sacha_c", AttnCommPolicy)])
def test_each_shipped_model_loads_plans_and_has_a_card(name: str, policy: type) -> None:
    norm = load_pretrained(name).heuristic_norm  # each records the observation it was trained on
    assert norm in HEURISTIC_NORMS
    venv = small_venv(2, 3, heuristic_norm=norm)
    model = load_pretrained(name, env=venv)
    assert isinstance(model, SACHA) and type(model.policy) is policy
    assert pretrained_path(name).stat().st_size < 20 * 2**20
    actions, state = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (6,) and np.isin(actions, range(5)).all() and state.shape[0] == 6
    card = model_card(name)
    for field in ("agent-steps", "wall time", "reproduce", "results"):
        assert field in card
    assert f'heuristic_norm="{norm}"' in card  # the card names the observation the model needs


def test_unknown_names_are_refused_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match="sacha, sacha_c"):
        load_pretrained("sacha_xl")
    assert set(PRETRAINED) == {"sacha", "sacha_c"}


def test_the_cli_takes_the_names_and_a_local_file_of_that_name_wins(tmp_path, monkeypatch) -> None:
    source = resolve_policy("sacha")
    assert source.kind == "model" and source.label == "sacha" and source.spec == str(pretrained_path("sacha"))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sacha").write_bytes(pretrained_path("sacha_c").read_bytes())
    assert resolve_policy("sacha").spec == "sacha"


def test_load_takes_an_env_with_other_row_counts_but_not_another_observation(tmp_path) -> None:
    norm = load_pretrained("sacha").heuristic_norm
    assert load_pretrained("sacha", env=small_venv(1, 5, heuristic_norm=norm)).n_envs == 5
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        load_pretrained("sacha", env=small_venv(1, 5, fov_size=7, heuristic_norm=norm))
    another = next(name for name in HEURISTIC_NORMS if name != norm)
    with pytest.raises(ValueError, match=f"trained with heuristic_norm='{norm}'"):
        load_pretrained("sacha", env=small_venv(1, 5, heuristic_norm=another))
