"""The range of every random seed thermopt takes (the CLI's ``--seed``, the service's ``seed``)."""

__all__ = ["SEED_MAX"]

# numpy's legacy seeding range, [0, 2³² − 1]: one range for the CLI and the service, so a run of
# either can be repeated through the other (review 18: the service stopped at 2³¹ − 1).
SEED_MAX = 2**32 - 1
