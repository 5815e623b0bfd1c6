"""CF-Track: the transformer actor (torch) and its exported, loadable form."""
