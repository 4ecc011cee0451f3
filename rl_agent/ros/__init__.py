"""The agent's ROS side: agent_node (over ``rl_agent.core``) and the graph environments that train and evaluate
through ``sim_node`` cells (``GraphEnv``, ``GraphVecEnv``)."""
