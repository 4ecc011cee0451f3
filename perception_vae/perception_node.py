"""perception_node: camera images -> VAE latent (LatentState) and state-similarity reward (Reward)."""
from kuka_cell.pending import not_built


def main(args=None, prog="perception_node") -> int:
    return not_built(prog, __doc__, "the VAE and its node are the subject of a later issue (Chapter 4); "
                     "nothing is published by this command yet", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
