"""Reference servers: the gRPC localization server (``locar serve``) and the ground-truth / logging
server (``locar groundtruth``)."""
