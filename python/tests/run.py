#!/usr/bin/env python3
"""ctest entry for the Python tests: `run.py MODULE [CLASS.TEST ...]` runs python/tests/MODULE.py (or
the named tests of it) with unittest.

Exit 77 (ctest SKIP_RETURN_CODE) when torch, numpy, cv2 or yaml cannot be imported (install them with
scripts/install-deps.sh --with-python) or when every test of the module skipped; else unittest's code."""
import importlib
import os
import sys
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # python/: the mepnav_torch package
sys.path.insert(0, HERE)


def main():
    missing = []
    for name in ("torch", "numpy", "cv2", "yaml"):
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        print(f"SKIP: python modules missing: {', '.join(missing)} (scripts/install-deps.sh --with-python)")
        return 77
    module = importlib.import_module(sys.argv[1])
    if len(sys.argv) > 2:
        suite = unittest.defaultTestLoader.loadTestsFromNames(sys.argv[2:], module)
    else:
        suite = unittest.defaultTestLoader.loadTestsFromModule(module)
    result = unittest.TextTestRunner(verbosity=2).run(suite)
    if not result.wasSuccessful():
        return 1
    if result.testsRun and len(result.skipped) == result.testsRun:
        for _, reason in result.skipped:
            print(f"SKIP: {reason}")
        return 77
    return 0


if __name__ == "__main__":
    sys.exit(main())
