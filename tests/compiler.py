"""Whether this machine can build generated C (a C compiler and make): the ``needs_cc`` mark."""

from __future__ import annotations

import shutil

import pytest

from pneucas.codegen import toolchain

try:
    toolchain.find_compiler()
    HAVE_CC = shutil.which("make") is not None
except toolchain.CompilerUnavailable:
    HAVE_CC = False

needs_cc = pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler and make")
