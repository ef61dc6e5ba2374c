"""Build hook for the one compiled piece of rlorca; everything else is in pyproject.toml.

rlorca/_kernel.c is the decision compiled, for a batch of agents (rlorca.decision). It is
optional: where it does not compile, rlorca decides with the numpy reference instead.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("rlorca._kernel", ["rlorca/_kernel.c"], depends=["rlorca/_obstacles.h", "rlorca/_detour.h", "rlorca/_one_agent.h", "rlorca/_routes.h"],
                            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-trapping-math"], optional=True)])
