"""From bags to numbers: the run report and the paper's benchmark."""
