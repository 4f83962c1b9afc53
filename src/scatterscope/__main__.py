import sys

from .cli import main

if __name__ == "__main__":  # not when a spawned worker process (Dask's) imports it as __mp_main__
    sys.exit(main())
