"""rl_agent: PPO agents over the cell (stable-baselines3)."""
