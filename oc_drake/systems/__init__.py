"""Drake `LeafSystem` wrappers around the cores, one per file, and the diagram builders."""
