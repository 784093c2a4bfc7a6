"""``python -m hybrid_assembly.cli``: the ``hybrid-assembly`` command."""

import sys

from hybrid_assembly.cli import main

sys.exit(main())
