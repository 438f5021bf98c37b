"""What an export tells the user: warnings, each said once per render."""


class ExportReport:
    """Warnings collected during export, each reported once to the user."""

    def __init__(self):
        self.warnings = []
        self.seconds = 0.0

    def warn(self, message):
        if message not in self.warnings:
            self.warnings.append(message)
