"""One declaration per parameter, and what is derived from it.

ParamSpec, its ROS descriptors, help, docs tables and typed structs (:mod:`fjr_params.spec`),
and the generator of the typed structs (:mod:`fjr_params.gen`).
"""
