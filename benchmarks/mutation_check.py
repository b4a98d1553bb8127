"""Mutation check of SACHA's wiring: apply each known wiring mistake to the sources, run the test that must catch it.

    python benchmarks/mutation_check.py     # prints CAUGHT / SURVIVED per mutation; exit 1 if any survived

Each mutation is one textual replacement in the package (restored afterwards, also on interrupt); the tests are
``tests/test_sacha_wiring.py`` or ``tests/test_paper_options.py``, selected by ``-k``. docs/algorithm.md lists the
mutations and their tests.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the test files the selectors pick from
TEST_FILES = ("tests/test_sacha_wiring.py", "tests/test_paper_options.py")
#: (file, original text, mutated text, -k selector of the test that must fail)
MUTATIONS = [
    ("sb3_sacha/sacha/policies.py", "    onehot[:, 0] = 0.0\n", "", "neighbour_input"),
    ("sb3_sacha/sacha/sacha.py", "polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)",
     "None", "polyak"),
    ("sb3_sacha/sacha/sacha.py", "polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)",
     "None", "polyak"),
    ("sb3_sacha/sacha/sacha.py", "next_q = self.critic_target(next_obs", "next_q = self.critic(next_obs", "td_target"),
    ("sb3_sacha/sacha/sacha.py", "next_actor = self.actor_target if self.actor_target is not None else self.actor",
     "next_actor = self.actor", "td_target_comes"),
    ("sb3_sacha/common/buffers.py", "weights = (1.0 / counts) / np.mean(1.0 / counts)", "weights = np.ones_like(counts)",
     "weights"),
    ("sb3_sacha/sacha/sacha.py", "ent_coef_loss = self.log_ent_coef * entropy_gap",
     "ent_coef_loss = -self.log_ent_coef * entropy_gap", "temperature"),
    ("sb3_sacha/sacha/sacha.py", "np.where(dones[:, None], 0.0, self._next_hidden)", "self._next_hidden", "restarts"),
    ("sb3_sacha/sacha/sacha.py", "self._last_hidden = None  # SB3 resets", "pass  # SB3 resets", "second_learn"),
    ("sb3_sacha/sacha/sacha.py", "self.policy.action_logits(self._last_obs, hidden) if self.policy.hidden_size",
     "(None, None) if self.policy.hidden_size", "warm_up"),
    ("sb3_sacha/sacha/policies.py", "    return th.bmm(match, slot_hidden)\n",
     "    return slot_hidden * slot_mask.unsqueeze(-1)\n", "carries_each_memory"),
    ("sb3_sacha/sacha/policies.py", "fov = obs.fov[obs.neighbor_rows.clamp(min=0), 0]", "fov = obs.fov[:, :]",
     "members_own_observations"),
]


def main() -> int:
    survived = 0
    for path, old, new, selector in MUTATIONS:
        target = ROOT / path
        source = target.read_text()
        if old not in source:
            print(f"{selector:16s} not applicable: {old.strip()[:60]!r} is no longer in {path}")
            survived += 1
            continue
        backup = Path(tempfile.mkstemp(suffix=".py")[1])
        shutil.copy2(target, backup)
        try:
            target.write_text(source.replace(old, new, 1))
            run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                                  *TEST_FILES, "-k", selector], capture_output=True, text=True, cwd=ROOT,
                                 env={**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"})
        finally:
            shutil.copy2(backup, target)
            backup.unlink()
        caught = run.returncode != 0
        survived += not caught
        print(f"{selector:16s} {'CAUGHT  ' if caught else 'SURVIVED'} {path}: {old.strip()[:70]!r}", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
