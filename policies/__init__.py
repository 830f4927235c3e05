"""Speed policies for the occluded crosswalk (docs/policies.md): the interface (``policies.base``), the registry
that names them (``policies.registry``, resolved lazily: importing this package imports no policy), the cache of
solved models, and one module per policy (``oracle``, ``baseline``, ``study_qmdp``, ``reach``, ``learned``), model
(``pomdp``, ``crossing_pomdp``), solver (``qmdp``, ``fib``) and belief filter (``belief``)."""
