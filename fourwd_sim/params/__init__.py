"""
The one parameter schema: every key, its type, unit and range, and the files that set them.

Bottom of the package (imports nothing of it but :mod:`fourwd_sim.errors`): the car's
frozen dataclasses and their checks (:mod:`.groups`, :mod:`.model_params`,
:mod:`.validation`, :mod:`.surfaces`), the controller's gains (:mod:`.controller_gains`),
the sensors (:mod:`.sensor_settings`), the nodes' own settings (:mod:`.node_settings`),
dotted keys (:mod:`.flat_keys`) and parameters files with rcl's YAML rules
(:mod:`.files`, :mod:`.rcl_yaml`).
"""
