"""What a prompt holds and how it is written, below every layer that builds one.

:mod:`dnia.prompting.modes` names the evaluation modes (which stages and cue
kinds a prompt holds), :mod:`dnia.prompting.prompts` writes the paper's
choice-selection prompts, :mod:`dnia.prompting.destination` finds the goal a
prompt names, and :mod:`dnia.prompting.item` is the item a scorer is given.
The loader's ``prompts`` config, the lm-eval export and the evaluation runner
all build prompts from here, so none of them reaches into another for them.
"""
