"""bag_record: rosbag2 record with the rosbags library (issue 4)."""
from kuka_cell.pending import not_built


def main(args=None, prog="bag_record") -> int:
    return not_built(prog, __doc__, "rosbag2 record is the subject of the record-and-replay issue", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
