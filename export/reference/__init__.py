"""numpy twins of what the runtime computes around the networks, for tests and fixtures.

Modules: ``correlation`` (patches and the 882-d two-level correlation feature) and ``graph`` (neighbours, SoftAgg
groupings and the update graph's integer inputs of an edge list; the reference's sliding-window edges).
"""
