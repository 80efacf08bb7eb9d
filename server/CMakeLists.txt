# placeholder: the server target is being written
