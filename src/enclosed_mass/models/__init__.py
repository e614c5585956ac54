"""The models: the engine description (:mod:`.description`, TOML engine files and the built-in
``engines/*.toml``), the virtual engine (:mod:`.virtual_engine`) and the closed-valve models the
estimators fit (:mod:`.closed_model`, :mod:`.reduced_model`).
"""
