"""The paper's gait controller as pure functions: genome -> Table 1 -> foot path -> joint angles."""
