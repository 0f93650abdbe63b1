"""`maple train` writes TensorBoard events beside metrics.csv: the same scalars under the same
names at step = epoch, read back here with TensorBoard's own event reader."""

import csv
import math

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def test_tensorboard_events_hold_every_metrics_csv_scalar(maple_run):
    rows = list(csv.DictReader(open(maple_run / "metrics.csv")))
    assert len(rows) == 2
    acc = EventAccumulator(str(maple_run / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    columns = [c for c in rows[0] if c != "epoch"]
    expected = {c for c in columns if any(math.isfinite(float(r[c])) for r in rows)}
    assert tags == expected, sorted(tags ^ expected)
    assert "train/qf1_loss" in tags and "eval/normalized_score" in tags
    for tag in tags:
        events = acc.Scalars(tag)
        want = [(int(r["epoch"]), float(r[tag])) for r in rows if math.isfinite(float(r[tag]))]
        assert [e.step for e in events] == [s for s, _ in want], tag
        for e, (_, v) in zip(events, want):
            # Stored as float32 (simple_value).
            assert math.isclose(e.value, v, rel_tol=1e-6, abs_tol=1e-30), (tag, e.value, v)
    # wall_time is the run's cumulative training seconds.
    secs = [float(r["time/epoch_secs"]) for r in rows]
    walls = [e.wall_time for e in acc.Scalars("updates")]
    assert math.isclose(walls[-1], sum(secs), rel_tol=1e-9)
