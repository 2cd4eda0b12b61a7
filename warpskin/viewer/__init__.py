"""``warpskin view``: a local web page playing a glTF or baked USD file with vendored three.js.

:mod:`warpskin.viewer.asset` picks (or converts) the model, :mod:`warpskin.viewer.server`
serves it with the page in ``static/`` on ``127.0.0.1`` only.
"""
