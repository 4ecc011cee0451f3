"""The perception layer: the VAEs of Chapter 4, their data, training and metrics, the encoder core (no rclpy)
and ``perception_vae.ros.perception_node`` (images -> latent and reward)."""

import cell_base  # noqa: F401, E402  (first: a program's clean stop on signals, cell_base.signals)
