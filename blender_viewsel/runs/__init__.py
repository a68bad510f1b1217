# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs that orchestrate the core over several volumes or machines: a folder of volumes (``batch``), a Dask
cluster (``cluster``, its tasks in ``cluster_tasks``).

They sit between the API and the backends: they start backends by name (``gpu.select_backend``) and drive
the core's steps (``core.preparation``, ``core.pipeline``); the core never imports them.
"""
