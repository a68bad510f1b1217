# SPDX-License-Identifier: GPL-3.0-or-later
"""The Result stored on the scene: written by a finished run, read by the operators, the panels and the API.

``Scene.viewsel`` keeps the full record as JSON (``result_json``), the volume it scored (``result_object``)
and the list the panel shows (``views``).
"""

from __future__ import annotations

import json

from ..core.errors import ViewselError
from ..core.result import Result
from ..core.view_measure import VIEW_MEASURES


def store_result(scene, obj, result) -> None:
    """Write ``result`` onto the scene: the JSON (the full record) and the list the UI shows."""
    props = scene.viewsel
    props.result_json = result.to_json()
    props.result_object = obj
    ranks = {view: rank for rank, view in enumerate(result.representatives, 1)}
    props.views.clear()
    for i, view in enumerate(result.views):
        item = props.views.add()
        item.index = i
        item.rank = ranks.get(i, 0)
        for measure in VIEW_MEASURES:
            value = getattr(view, measure.name)
            setattr(item, measure.name, -1.0 if value is None else value)
        item.region = view.partition
        item.direction = view.direction
        item.adds = result.coverage.adds(item.rank - 1) if item.rank and result.coverage else -1.0
    props.coverage_text = result.coverage.sentence(len(result.views)) if result.coverage else ""
    # Set without looking through: storing a result must not move the user's view.
    props["active_index"] = result.representatives[0] if result.representatives else -1


def stored_result(scene):
    """The scene's last Result, or a clear error when there is none."""
    text = scene.viewsel.result_json
    if not text:
        raise ViewselError("no views scored yet: run Evaluate Views first")
    return Result.from_dict(json.loads(text))


def result_object(scene):
    """The volume the scene's last Result scored, or a clear error when it has left the scene."""
    obj = scene.viewsel.result_object
    if obj is None or scene.objects.get(obj.name) is None:
        raise ViewselError("the scored volume is no longer in the scene: run Evaluate Views again")
    return obj


def result_and_volume(scene):
    """(the scene's last Result, the volume it scored), or a clear error when either is gone."""
    return stored_result(scene), result_object(scene)
