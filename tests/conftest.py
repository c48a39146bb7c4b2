"""Taichi starts once per process: start it here with every core, so that whichever test runs first
cannot pin the whole session to one thread (and the serial-vs-parallel kernel tests always run)."""

import kernels

kernels.init()
