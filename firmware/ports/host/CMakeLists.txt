# host port
