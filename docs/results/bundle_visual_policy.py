"""Copy a visual-loop policy run into rl_agent/models/NAME with its card, pointing at a bundled VAE of the same model_id.

    .venv/bin/python docs/results/bundle_visual_policy.py RUN NAME BUNDLED_VAE ROWS.json [POLICY_LABEL]

ROWS.json holds Table 4.2 rows (reproduce's results.json or evaluate --json); the rows of this policy
(label, default: all) go into the card as its evaluation.
"""
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from perception_vae.model import digest  # noqa: E402
from rl_agent.visual_eval import markdown  # noqa: E402

run, name, vae, rows_path = Path(sys.argv[1]), sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4])
label = sys.argv[5] if len(sys.argv) > 5 else None
root = Path(__file__).resolve().parents[2]
out = root / "rl_agent" / "models" / name
out.mkdir(parents=True, exist_ok=True)
card = json.loads((run / "card.json").read_text())
if card.get("vae_model_id") != digest(vae):
    sys.exit(f"{vae} is model {digest(vae)}, the policy was trained on {card.get('vae_model_id')}")
for f in ("model.zip", "normalization.npz"):
    shutil.copy2(run / f, out / f)
rel = str(vae.resolve().relative_to(root))
card["config"]["vae"] = rel
card["bundled_from"] = str(run)
rows = [r for r in json.loads(rows_path.read_text()) if label is None or r["policy"] == label]
card["evaluation"] = {"table": "4.2", "rows": rows, "source": str(rows_path)}
config = json.loads((run / "config.json").read_text())
config["vae"] = rel
(out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
(out / "card.json").write_text(json.dumps(card, indent=2) + "\n")
lines = [f"# Policy card: {name}", "", f"- command: `{card['command']}`", f"- algorithm: {card['algo']}, seed {card['seed']}",
         f"- revision: {card['revision']}", f"- observation: the latent of `{rel}` (model_id {card['vae_model_id']}); "
         f"reward {card['config']['reward']}; goal {card['config']['goal']}; goal-conditioned "
         f"{card['config']['goal_conditioned']}", f"- env: {json.dumps(card['env_kwargs'])}",
         f"- env steps: {card['env_steps']} ({card['n_envs']} envs), training time {card['train_seconds']} s, "
         f"device {card['device']} (REDUCED budget)", f"- finished: {card['finished']}", "",
         f"Evaluation ({rows_path.name}, {rows[0]['episodes'] if rows else 0} episodes per initial distance; success is "
         "the last state within the state tolerance):", "", markdown(rows)]
(out / "card.md").write_text("\n".join(lines) + "\n")
print(f"bundled {run} -> {out}")
