"""What runs on top of the library: the command line, the browser view, the plots and the
comparison of the resolvers."""
