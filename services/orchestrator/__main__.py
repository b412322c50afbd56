"""``python -m castsim.services.orchestrator`` = ``castsim orchestrator`` (ended by `exit_now`,
as that is: the interpreter's teardown would restore SIGTERM's default during a stop)."""
from castsim._exit import exit_now
from castsim.services.orchestrator.service import main

if __name__ == "__main__":
    exit_now(main())
