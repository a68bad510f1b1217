# SPDX-License-Identifier: GPL-3.0-or-later
"""Scoring a volume object: inputs from the scene and a steppable job (its result is stored by ``stored``)."""

from __future__ import annotations

from types import SimpleNamespace

import bpy

from ..core.errors import ViewselError
from ..core.settings import ExploreOptions, Settings, ViewOptions
from . import stored, transfer, volume
from .properties import options_named_as_shown


def run_inputs(props):
    """(Settings, ViewSphere, backend name) from the panel's ``Scene.viewsel`` (None: the defaults), checked."""
    from ..core.view_sphere import parse_sphere

    settings = Settings() if props is None else Settings.from_options(props, properties=True)
    views = ViewOptions() if props is None else ViewOptions.from_options(props)
    sphere = parse_sphere(views.sphere)
    with options_named_as_shown():
        settings.check(sphere.count)
    return settings, sphere, views.backend


class Job:
    """A pipeline generator (``pipeline.evaluate``, ``timevarying.evaluate_series``) stepped to its result.

    ``store(scene, obj, result)`` writes the result; nothing touches the scene until ``store()``, so
    cancelling (``close()``) leaves it as it was. ``warnings`` and ``reason`` come from choosing the backend.
    """

    def __init__(self, generator, store, obj, warnings: list[str], reason=None):
        self._generator = generator
        self._store = store
        self.obj = obj
        self.object_name = obj.name
        self.warnings = warnings
        self.reason = reason
        self.fraction = 0.0
        self.message = "starting"
        self.result = None
        self.stored = False
        # Undoes what making the job put in the file (the Series path's new object), when it is closed unstored.
        self.cleanup = None

    def step(self) -> bool:
        """Advance by one progress report; True when the result is ready."""
        try:
            with options_named_as_shown():
                progress = next(self._generator)
        except StopIteration as stop:
            self.result = stop.value
            self.fraction, self.message = 1.0, "done"
            return True
        self.fraction, self.message = progress.fraction, progress.message
        return False

    def run(self, progress=None):
        """Step to the end (the background path), telling ``progress(fraction, message)`` on the way."""
        while not self.step():
            if progress is not None:
                progress(self.fraction, self.message)
        return self.result

    def close(self) -> None:
        """Stop early: the generator's ``with backend`` block frees the backend; ``cleanup`` (if any) runs."""
        try:
            self._generator.close()
        finally:
            cleanup, self.cleanup = self.cleanup, None
            if cleanup is not None and not self.stored:
                cleanup()

    def store(self, scene) -> None:
        """Write the result; a clear error when the volume object was deleted while the job ran."""
        self.check_object()
        self._store(scene, self.obj, self.result)
        self.stored = True

    def check_object(self) -> None:
        """Refuse to go on when the volume object was deleted (or undone) since the job began; a rename is fine."""
        try:
            name = self.obj.name  # a removed object's reference raises ReferenceError
            alive = bpy.data.objects.get(name) == self.obj
        except ReferenceError:
            alive = False
        if not alive:
            raise ViewselError(
                f"the volume object {self.object_name!r} was deleted (or undone) during the run: nothing was stored; "
                "run it again"
            )


class EvaluationJob(Job):
    """``pipeline.evaluate`` for one volume object (the active one unless given), with the panel's settings."""

    def __init__(self, context, obj=None):
        from ..core.formats import read_importance
        from ..core.pipeline import evaluate
        from ..core.preparation import size_note
        from ..gpu import select_backend

        props = context.scene.viewsel
        obj = obj or volume.active_volume(context)
        data = volume.read_object_volume(obj)
        tf = transfer.scene_transfer_function(obj, context.scene, [data])
        changed = volume.changed_range_warning(obj, [data])
        large = size_note(data.shape, Settings.from_options(props, properties=True))
        warnings = [w for w in (changed, large and str(large.named(lambda option: option.label))) if w]
        importance = None
        if props.importance_path:
            importance = read_importance(bpy.path.abspath(props.importance_path), data)
        settings, sphere, backend_name = run_inputs(props)
        seen = context.scene.viewsel_explore  # how the views are seen (its starting_points is the panel's list)
        explore = ExploreOptions.from_options(
            SimpleNamespace(projection=seen.projection, distance=seen.distance), properties=True
        )
        with options_named_as_shown():
            explore.check_values()
        backend, reason = select_backend(backend_name, perspective=explore.perspective, log=warnings.append)
        generator = volume.noting_frame(evaluate(data, tf, sphere, backend, settings, importance, explore), obj)
        super().__init__(generator, stored.store_result, obj, warnings, reason)
