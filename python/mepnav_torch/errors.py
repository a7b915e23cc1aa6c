"""One error type: a single line naming the file (and line, column, field) like mepnav::Error."""


class MepnavError(ValueError):
    """Bad outside input: str(error) is one line, 'FILE[:LINE[:COL]]: field 'F': message'."""

    def __init__(self, message, file="", line=0, column=0, field=""):
        self.file, self.line, self.column, self.field = file, line, column, field
        where = file
        if file and line:
            where += f":{line}"
            if column:
                where += f":{column}"
        text = message if not field else f"field '{field}': {message}"
        super().__init__(f"{where}: {text}" if where else text)
