"""Shared pytest fixtures.

Every test that takes a ``device`` argument runs once per Warp device: always on ``cpu``, and on
``cuda:0`` when one is present (the GPU runs go through the device tool, never CI).
"""
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # no module-load chatter
wp.init()


def _devices():
    devs = ["cpu"]
    if wp.is_cuda_available():
        devs.append("cuda:0")
    return devs


def pytest_generate_tests(metafunc):
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", _devices())
