"""Visualisation: live plots and recordings in Rerun (`rerun_log`, the only module that talks
to Rerun) and the `view` command. Nothing here is imported by the controllers or observers."""
