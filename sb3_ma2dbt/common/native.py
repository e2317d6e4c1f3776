"""The native-code builder, :mod:`envs.native` (it lives there so that ``envs/`` needs nothing from here).

This name is the same module object, not a copy, so that patching ``native.compiler`` in a test applies to both
the escort step and the decision path.
"""

import sys

from envs import native

sys.modules[__name__] = native
