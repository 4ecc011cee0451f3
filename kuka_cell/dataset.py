"""dataset from-bag: (o_t, a_t, o_{t+1}) VAE training sets from recorded bags (issue 4)."""
from kuka_cell.pending import not_built


def main(args=None, prog="kuka-cell dataset") -> int:
    return not_built(prog, __doc__, "datasets from bags are the subject of the record-and-replay issue", args=args)
