"""Reference solutions of the exercises: the starters of ``book/exercises/`` with the gaps filled."""
