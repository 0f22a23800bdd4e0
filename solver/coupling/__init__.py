"""Two-way fluid–particle coupling: the only package that imports both ``dem`` and ``fluid``.

Built so far: the fluid force laws on a particle (``forces``). Deposition, interpolation
and the coupled time step are the coupling issue's remaining work.
"""
