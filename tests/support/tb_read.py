"""Reads every scalar of a TensorBoard log directory with TensorBoard's own event reader
and prints them as JSON: {"file_version": ..., "scalars": {tag: [[step, value], ...]}}.

Used by tests/tensorboard.rs to check that airsep's event files are what TensorBoard
expects, not merely what airsep's own writer thinks it wrote."""

import json
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main() -> None:
    logdir = sys.argv[1]
    # size_guidance 0 keeps every event: the default reservoir would drop some.
    acc = EventAccumulator(logdir, size_guidance={"scalars": 0})
    acc.Reload()
    scalars = {
        tag: [[ev.step, ev.value] for ev in acc.Scalars(tag)]
        for tag in acc.Tags()["scalars"]
    }
    json.dump({"file_version": acc.file_version, "scalars": scalars}, sys.stdout)


if __name__ == "__main__":
    main()
