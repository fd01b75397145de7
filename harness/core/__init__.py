"""The contract layer: what `tasks/` and `methods/` may import, and all they may import of the harness.

    api.py       the data types that cross between tasks, methods and the runner; the Method and
                 Policy base classes; what `fit` receives (TrainRequest) and what an episode hands
                 a policy (Episode)
    errors.py    errors whose message tells the user what to fix
    registry.py  the typed registry (lazy entries, duplicates refused, near-miss suggestions)
    identity.py  canonical hashing: unit ids, config hashes, content keys
    geometry.py  depth + camera -> world XYZ, projection (the Observation's pointmap convention)

Nothing here imports the application (runner, catalog, CLI, tables), `tasks` or `methods`:
import-linter's contracts in pyproject.toml keep it so.
"""
