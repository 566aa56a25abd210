"""The nmpcb command, the launcher, the graph table, `nmpcb demo` and `nmpcb robot`.

They are `cli`, `launcher`, `graph` and `demo`; launch files are in launch/, configs in config/.
"""
