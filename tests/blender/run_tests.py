"""Entry point of the tests inside Blender (run by tools/blender-tests.sh):

    blender -b --factory-startup --python-exit-code 1 -P tests/blender/run_tests.py -- ARGS

BLENDER_USER_SCRIPTS must hold addons/hirad (the wrapper makes it). Enables the add-on, runs
pytest on tests/blender with ARGS and exits with pytest's status.
"""

import os
import sys

import addon_utils
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))


def main() -> int:
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    module = addon_utils.enable("hirad", default_set=True)
    if module is None:
        print("run_tests.py: the add-on 'hirad' did not enable (is BLENDER_USER_SCRIPTS set "
              "to a folder with addons/hirad?)", file=sys.stderr)
        return 1
    return int(pytest.main([HERE, "-q", "-p", "no:cacheprovider", *args]))


if __name__ == "__main__":
    sys.exit(main())  # Blender exits with a -P script's SystemExit code
