"""Build hook for the one compiled piece of rlorca; everything else is in pyproject.toml.

rlorca/_kernel.c is one agent's decision in C (rlorca.decision._decide_compiled). It is
optional: where it does not compile, rlorca runs the identical float path instead.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("rlorca._kernel", ["rlorca/_kernel.c"], extra_compile_args=["-O2"], optional=True)])
