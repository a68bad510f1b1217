# SPDX-License-Identifier: GPL-3.0-or-later
"""What a headless render tells its user: its progress and estimate, and none of Blender's own lines."""

from __future__ import annotations

import os
import time

import bpy

from blender_viewsel.core.settings import StillsOptions
from blender_viewsel.scene import render_log, stills


def test_progress_says_samples_time_left_and_a_long_runs_estimate_with_faster_settings(monkeypatch):
    told = []
    progress = render_log.Progress(5, StillsOptions().faster(), told.append)
    now = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    handler = progress.on_stats("view_01.png", 90.0)
    handler("Mem: 5M | Sample 0/32")  # setting up: nothing to say
    assert told == []
    now[0] = 130.0  # 40 s in, 4 of 32 samples: 320 s a still, 1600 s for five
    handler("Remaining: 04:40.00 | Mem: 6M | Sample 4/32")
    assert told[0] == "note: about 5 min a render here, 27 min for all 5; faster: --resolution 640, --samples 16"
    assert told[1] == "  view_01.png: sample 4/32, 40 s, 04:40.00 left"
    now[0] = 131.0
    handler("Remaining: 04:30.00 | Mem: 6M | Sample 5/32")  # within PROGRESS_EVERY of the last line
    assert len(told) == 2


def test_a_short_run_is_not_called_long():
    told = []
    progress = render_log.Progress(2, "", told.append)
    handler = progress.on_stats("view_01.png", time.monotonic() - 4.0)
    handler("Sample 16/16")
    assert progress.estimated and told == []


def test_blender_lines_are_held_back_in_the_background_but_errors(capfd):
    assert bpy.app.background
    with render_log.held_back(print):
        os.write(1, b"00:01.5  cycles | WARNING CUEW initialization failed: Error opening the library\n")
        os.write(2, b"Fra:1 Mem:4M | Sample 3/8\nERROR: something Blender failed at\n")
        print("our own line")
    out, err = capfd.readouterr()
    assert "CUEW" not in out + err and "Sample 3/8" not in out + err
    assert "our own line" in out and "blender: ERROR: something Blender failed at" in out


def test_a_headless_still_keeps_blenders_lines_out_of_the_terminal(scored, tmp_path, capfd):
    bpy.ops.viewsel.create_cameras()
    options = StillsOptions(resolution=24, samples=1, aspect="1:1", denoise="off", render_views="1")
    stills.render_stills(bpy.context.scene, tmp_path / "stills", options)
    out, err = capfd.readouterr()
    assert "rendering rank_001.png (1 of 1: 24 x 24, 1 samples)" in out and "wrote" in out
    assert "Saved:" not in out + err and "CUEW" not in out + err
    stills.render_stills(
        bpy.context.scene, tmp_path / "again", StillsOptions(**{**vars(options), "blender_output": True})
    )
    out, err = capfd.readouterr()
    assert "Saved:" in out + err  # asked for: Blender's own lines come through


def test_eevee_without_a_gpu_is_warned_with_the_faster_engine(monkeypatch):
    told = []
    monkeypatch.setattr(render_log, "software_gpu", lambda: "llvmpipe (LLVM 15.0.6, 256 bits)")
    with stills.render_setup(bpy.context.scene, StillsOptions(engine="EEVEE", samples=4), told.append):
        assert bpy.context.scene.eevee.taa_render_samples == 4
    assert any("EEVEE renders on the GPU" in line and "llvmpipe" in line and "--engine CYCLES" in line
               for line in told)  # fmt: skip
    told.clear()
    with stills.render_setup(bpy.context.scene, StillsOptions(samples=4), told.append):
        pass
    assert not any("EEVEE" in line for line in told)  # Cycles: nothing to warn
