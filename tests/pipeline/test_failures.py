"""What a run could not do, per item (PipelineResult.failures): the summaries of each stage's
failures in one place, for the CLI's closing table and ``--json``."""

from __future__ import annotations

from typing import Any

from aerofit.pipeline import PipelineResult, StageRecord, demo_spec


def _result(summaries: dict[str, dict[str, Any]]) -> PipelineResult:
    return PipelineResult(demo_spec(), [StageRecord(s, f"{s}-run", False, 0.0, d) for s, d in summaries.items()],
                          None, 0.0)


def test_failures_name_the_stage_the_item_and_why() -> None:
    res = _result({
        "ingest": {"n_maneuvers": 4},
        "preprocess": {"n": 4, "failed": {"m1": "m1: ChannelError: no channel 'q'"}, "notes": {}},
        "calibrate": {"blocks": {"B1": {"success": True, "message": "converged"},
                                 "B2": {"success": False, "message": "did not converge in 40 iterations"}},
                      "failed": ["B2"], "left_out": {"m3": "unrepaired dropouts in ax"},
                      "not_applied": {"m5": "calibration of block B1 not applied (DataError: x); left uncorrected"}},
        "reconstruct": {"n": 3, "failed": {}},
        "output_error": {"failed": ["m4: not converged [max_iterations]",
                                    "m2: TaskFailure: worker failure: KilledWorker"]},
        "blend": {"checks": {"passed": False, "max_slope_kink_exact": 0.03, "new_extrema": []}},
    })
    assert res.failures() == {
        "preprocess": {"m1": "m1: ChannelError: no channel 'q'"},
        "calibrate": {"B2": "did not converge in 40 iterations",
                      "m3": "left out of its block's fit: unrepaired dropouts in ax",
                      "m5": "calibration of block B1 not applied (DataError: x); left uncorrected"},
        "output_error": {"m4": "not converged [max_iterations]", "m2": "TaskFailure: worker failure: KilledWorker"},
        "blend": {"model checks": "slope kink at a band edge 0.03 (limit 0.01)"},
    }
    assert res.to_dict()["failures"] == res.failures()


def test_a_run_that_did_everything_has_no_failures() -> None:
    assert _result({"preprocess": {"n": 2, "failed": {}}, "calibrate": {"blocks": {}, "failed": [], "left_out": {}},
                    "blend": {"checks": {"passed": True}}, "validate": {"summary": {}}}).failures() == {}
