"""The application layer: the command line, the experiment runner, ``tclflex reproduce`` and its report, and the
run folders' files. Nothing below it prints or parses arguments."""
