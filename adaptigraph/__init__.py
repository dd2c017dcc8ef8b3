"""AdaptiGraph: material-conditioned graph dynamics with few-shot physical property adaptation."""
