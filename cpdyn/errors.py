"""The one exception type users see: its message says what is wrong, in which file, and what to do."""


class CpdynError(Exception):
    pass
