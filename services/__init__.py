"""Process entry points (camera, tracker, controller, base, router, ...): one node each.

The folder is ``services/``; the package installs as ``episervo_services`` (a generic
``services`` would collide with a user's own). Imported by its folder name, it says so."""

if __name__ == "services":
    from episervo.program.renamed import refuse_old_name

    refuse_old_name("services", "episervo_services", "the node programs package")
