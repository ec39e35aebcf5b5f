"""The schema registry: the id of every JSON document twinguard writes, in one place. A reader
checks the id before it trusts the document; bump the version when a field changes meaning."""

from __future__ import annotations

REPORT = "twinguard.safety-report/1"  # report.json of `twinguard verify`
SCHEDULER = "twinguard.scheduler/1"  # scheduler*.json: the reachable states and their actions
POLICY_MAP = "twinguard.policy-map/1"  # policy_map.json, policy_t0.json ...: every decision state
MISSION_LOG = "twinguard.mission-log/2"  # mission.jsonl of `twinguard monitor`: hash-chained records
MISSION_LOG_1 = "twinguard.mission-log/1"  # the same without the hash chain (read, never resumed)
PREDICTION = "twinguard.prediction/1"  # prediction.json of `twinguard predict`
MODEL_PREDICTION = "twinguard.model-prediction/1"  # prediction.json of `twinguard predict MODEL.prism`
SENSORS = "twinguard.sensors/1"  # sensors.json of `twinguard sensors`: the confusion model
CAMPAIGN = "twinguard.campaign/1"  # campaign.json of `twinguard campaign`: statistics of missions
CAMPAIGN_TIMINGS = "twinguard.campaign-timings/1"  # timings.json of a campaign: its wall-clock figures
SWEEP = "twinguard.sweep/1"  # sweep.json of `twinguard sweep`: one campaign per configuration
INSPECT = "twinguard.inspect/1"  # `twinguard inspect --json`: what a PRISM file declares and builds
MISSION_SUMMARY = "twinguard.mission-summary/1"  # `twinguard monitor --json`: the mission's summary
EVALUATION = "twinguard.evaluation/1"  # `twinguard evaluate --json`: a stored scheduler at a point or over a box
EXPLANATION = "twinguard.explanation/1"  # explanation.json: crash paths, critical states, witness
