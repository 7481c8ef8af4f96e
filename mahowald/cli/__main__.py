"""``python -m mahowald.cli`` runs the ``snn`` command."""
import sys

from . import main

sys.exit(main())
