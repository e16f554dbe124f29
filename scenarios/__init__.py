"""The shipped scenarios as package data: installed as ``agvsim.scenarios``.

``agvsim.constants.SCENARIOS_DIR`` finds them; ``agvsim run NAME.yaml`` falls back to them.
"""
