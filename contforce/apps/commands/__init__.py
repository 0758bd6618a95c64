"""The commands, one module each: `model`, `sweep`, `estimate`, `sensors`,
`figures`. Each has `PARSER` (the subparser's help and description),
`add_arguments(parser)` and `run(args) -> exit status`; `contforce.apps.cli`
dispatches to them."""
