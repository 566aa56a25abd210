"""The nmpcb command (`cli`), the launcher (`launcher`), the graph table (`graph`), `nmpcb demo`
and `nmpcb robot` (`demo`); launch files in launch/, configs in config/.
"""
