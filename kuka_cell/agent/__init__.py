"""kuka_cell.agent: PPO agents over the cell (stable-baselines3)."""
