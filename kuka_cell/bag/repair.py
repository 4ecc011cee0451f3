"""bag_repair: rosbag2 repair with the rosbags library (issue 4)."""
from kuka_cell.pending import not_built


def main(args=None, prog="bag_repair") -> int:
    return not_built(prog, __doc__, "rosbag2 repair is the subject of the record-and-replay issue", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
