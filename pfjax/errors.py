"""The one error type for bad datasets and inputs; the CLI prints it and exits 2."""


class DatasetError(Exception):
    """A dataset or input file is unusable. The message names file, record token, field and value."""

    def __init__(self, message: str, *, file=None, token=None, field=None, value=None):
        parts = [message]
        if file is not None:
            parts.append(f"file={file}")
        if token is not None:
            parts.append(f"token={token}")
        if field is not None:
            parts.append(f"field={field}")
        if value is not None:
            v = repr(value)
            parts.append(f"value={v if len(v) < 200 else v[:200] + '...'}")
        super().__init__("; ".join(parts))
        self.file, self.token, self.field, self.value = file, token, field, value
