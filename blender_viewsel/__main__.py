# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m blender_viewsel``."""

import sys

from .cli import main

sys.exit(main())
