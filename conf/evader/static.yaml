# Static evader (SPEC §5): never moves. Schema: pebs.baselines.evaders.StaticEvader.Params.
defaults:
  - static_schema
  - _self_

_target_: pebs.baselines.evaders.StaticEvader
name: static
