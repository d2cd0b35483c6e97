"""Suite-wide settings: property-based tests are deterministic (the same examples on every run and on
every machine), so a CI run cannot pass or fail by the luck of the draw."""

from hypothesis import settings

settings.register_profile("hilnav", derandomize=True, database=None, print_blob=True)
settings.load_profile("hilnav")
