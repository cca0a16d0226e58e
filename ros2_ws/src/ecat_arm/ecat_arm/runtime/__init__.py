"""Starting and running the graph: launcher, composition, executors, the in-process runner."""
