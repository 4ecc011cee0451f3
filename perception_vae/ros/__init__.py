"""perception_node: images in, latent and reward out, over the encoder core ``perception_vae.core``."""
