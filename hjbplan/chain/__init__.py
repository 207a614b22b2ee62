"""The Kushner–Dupuis controlled Markov chain of eq. (7)–(8): control rules, weights, the Bellman
update in difference form (:mod:`.control`) and its numba twin (:mod:`._sweep`)."""
