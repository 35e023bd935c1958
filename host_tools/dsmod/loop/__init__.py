"""The LCM loop: child processes and signals (``process``), private network namespaces (``netns``), the
LCM receiver (``lcmbus``), LCM logs of demonstrations (``lcmlog``), ``dsmod sim`` (``sim``), the recorder
(``record``), the scripted teacher (``teacher``) and load runs (``soak``)."""
