"""The one error type of the bag layer."""


class BagError(ValueError):
    """A bag that cannot be read or written as asked.

    The message always names the file (or folder) and what is wrong with it: missing, not a bag,
    truncated or corrupted (with the byte offset where it broke), an unknown message type, an
    absent topic (with the topics that exist) or a topic of another type than expected.
    """
