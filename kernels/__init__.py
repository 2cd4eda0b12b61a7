"""Warp device code of warpskin, installed as ``warpskin.kernels``.

Modules here import only ``warp`` and their siblings (a test enforces it); host code in
``warpskin/`` launches them.
"""
