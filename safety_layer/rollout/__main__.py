"""`python -m safety_layer.rollout`: safety-rollout until its console script is declared."""

from safety_layer.rollout.cli import main

if __name__ == "__main__":
    main()
