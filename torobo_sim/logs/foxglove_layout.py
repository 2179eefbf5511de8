"""The Foxglove layout of a run log (docs/foxglove_layout.json), built from the log's own
topic and field names so it cannot drift from them: the 3D panel (the robot from
``/torobo/robot`` on the ``/tf`` frames, the human's force from ``/torobo/human_force``),
plots of w, E_r and the excess torque (with the human force), and each observed joint,
observed against predicted. The format is the app's layout file (Layouts > Import from
file); the same layout fits a live ``run --live --foxglove`` stream.

    python -m torobo_sim.logs.foxglove_layout docs/foxglove_layout.json
"""

from __future__ import annotations

import json
import sys

from torobo_sim.logs import schema
from torobo_sim.robot.joints import OBSERVED_JOINTS

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd")


def _series(field: str, label: str, colour: str) -> dict:
    assert field.split("[")[0] in schema.STEP_FIELD_NAMES, field
    return {"value": f"{schema.STEP_TOPIC}.{field}", "enabled": True, "timestampMethod": "receiveTime",
            "label": label, "color": colour}


def _plot(title: str, series: list[dict], **extra) -> dict:
    return {"title": title, "paths": series, "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
            "legendDisplay": "floating", "showPlotValuesInLegend": True, "isSynced": True, "xAxisVal": "timestamp",
            "sidebarDimension": 240, **extra}


def layout() -> dict:
    three_d = {
        "followTf": "world",
        "followMode": "follow-none",
        "scene": {"enableStats": False},
        "cameraState": {"perspective": True, "distance": 3.0, "phi": 70.0, "thetaOffset": 130.0,
                        "target": [0.3, 0.0, 0.9], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                        "fovy": 45, "near": 0.01, "far": 100},
        "topics": {schema.ROBOT_SCENE_TOPIC: {"visible": True}, schema.HUMAN_FORCE_TOPIC: {"visible": True}},
        "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "frameId": "world", "size": 4,
                            "divisions": 16, "lineWidth": 1, "color": "#248eff", "position": [0, 0, 0],
                            "rotation": [0, 0, 0], "order": 1}},
    }
    panels = {
        "3D!robot": three_d,
        "Plot!w": _plot("meta-prior w (high >= sqrt(w_H w_L))", [_series("w", "w", COLOURS[0])]),
        "Plot!E_r": _plot("E_r: the window mean, and the E_r the regulator reads",
                          [_series("recon_error_avg", "E_r", COLOURS[1]),
                           _series("regulator_input", "regulator input", COLOURS[2])]),
        "Plot!torque": _plot("excess torque (N*m) and human force (N)",
                             [_series("excess_torque", "excess torque", COLOURS[4]),
                              _series("human_force", "human force", COLOURS[3])]),
    }
    for i, joint in enumerate(OBSERVED_JOINTS):
        panels[f"Plot!joint{i}"] = _plot(f"{joint}: observed X_t vs predicted (x_pred leads by one step)",
                                         [_series(f"x_obs[{i}]", "observed", COLOURS[0]),
                                          _series(f"x_pred[{i}]", "predicted for t+1", COLOURS[1])])
    metrics = {"direction": "column", "first": "Plot!w",
               "second": {"direction": "column", "first": "Plot!E_r", "second": "Plot!torque", "splitPercentage": 50},
               "splitPercentage": 33}
    joints = {"direction": "column",
              "first": {"direction": "row", "first": "Plot!joint0", "second": "Plot!joint1"},
              "second": {"direction": "row", "first": "Plot!joint2", "second": "Plot!joint3"}}
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {"direction": "row", "first": "3D!robot",
                   "second": {"direction": "column", "first": metrics, "second": joints, "splitPercentage": 55},
                   "splitPercentage": 50},
    }


def layout_json() -> str:
    return json.dumps(layout(), indent=2) + "\n"


if __name__ == "__main__":
    from torobo_sim.fileio import write_text

    write_text(sys.argv[1], layout_json())
    print(f"wrote {sys.argv[1]}")
